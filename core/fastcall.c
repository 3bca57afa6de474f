/* The fast call of a generated function: a CPython extension (no NumPy headers).
 *
 * ctypes spends about 1.3 us per call of a generated function on converting its
 * arguments and copying the inputs into buffers; that is as much as M or the bias of a
 * spatial robot costs to compute. A Function object made once per generated function
 * takes its inputs through the buffer protocol, so the C function reads the caller's
 * arrays in place, and writes the output buffers it was given (NumPy arrays owned by
 * capture_ctrl._ffi.CompiledFunction, which it keeps alive). An input that is not a
 * C-contiguous float64 buffer is converted by the `convert` callable first (numpy's
 * ascontiguousarray); one that overlaps an output is copied to its own input buffer, since
 * generated code may write an output before it has read every input.
 *
 * Built by capture_ctrl_codegen.ensure_fastcall into the cache folder, per Python ABI and
 * source hash; capture_ctrl._ffi falls back to ctypes where it cannot be built.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

typedef int (*generated_fn)(const double **arg, double **res, long long *iw, double *w, int mem);

#define MAX_PORTS 16

typedef struct {
    PyObject_HEAD
    generated_fn fn;
    Py_ssize_t n_in;
    Py_ssize_t in_size[MAX_PORTS];  /* entries of each input */
    int in_checked[MAX_PORTS];      /* checked finite by into_finite */
    double *in_buf[MAX_PORTS];      /* each input's own buffer, for an aliased input */
    const double **arg;             /* n_arg pointers, the first n_in set per call */
    double **res;                   /* n_res pointers to the output buffers */
    Py_ssize_t n_res_used;
    Py_ssize_t out_size[MAX_PORTS];
    long long *iw;
    double *w;
    PyObject *outputs;              /* what a call returns: the list of output arrays */
    PyObject *convert;              /* x -> a C-contiguous float64 array */
    PyObject *keep;                 /* owner of every buffer above */
    PyObject *name;
    PyObject *in_names;             /* tuple of str, for messages */
} Function;

static void Function_dealloc(Function *self) {
    PyMem_Free(self->arg);
    PyMem_Free(self->res);
    Py_XDECREF(self->outputs);
    Py_XDECREF(self->convert);
    Py_XDECREF(self->keep);
    Py_XDECREF(self->name);
    Py_XDECREF(self->in_names);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int address_list(PyObject *seq, void **out, Py_ssize_t n, const char *what) {
    if (!PyTuple_Check(seq) || PyTuple_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_TypeError, "%s: a tuple of %zd addresses expected", what, n);
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        out[i] = PyLong_AsVoidPtr(PyTuple_GET_ITEM(seq, i));
        if (PyErr_Occurred()) return -1;
    }
    return 0;
}

/* Function(name, in_names, in_checked, fn, in_sizes, in_buffers, n_arg, out_sizes, out_buffers, n_res,
 *          iw, w, outputs, convert, keep) -- sizes in entries, buffers and fn as addresses. */
static int Function_init(Function *self, PyObject *args, PyObject *kwds) {
    (void)kwds;
    PyObject *name, *in_names, *in_checked, *fn, *in_sizes, *in_bufs, *out_sizes, *out_bufs, *iw, *w, *outputs, *convert, *keep;
    Py_ssize_t n_arg, n_res;
    if (!PyArg_ParseTuple(args, "UO!O!OOOnOOnOOOOO", &name, &PyTuple_Type, &in_names, &PyTuple_Type, &in_checked, &fn, &in_sizes, &in_bufs, &n_arg, &out_sizes, &out_bufs,
                          &n_res, &iw, &w, &outputs, &convert, &keep))
        return -1;
    if (!PyTuple_Check(in_sizes) || !PyTuple_Check(out_sizes)) {
        PyErr_SetString(PyExc_TypeError, "the sizes must be tuples");
        return -1;
    }
    Py_ssize_t n_in = PyTuple_GET_SIZE(in_sizes), n_out = PyTuple_GET_SIZE(out_sizes);
    if (n_in > MAX_PORTS || n_out > MAX_PORTS || n_in > n_arg || n_out > n_res || PyTuple_GET_SIZE(in_names) != n_in ||
        PyTuple_GET_SIZE(in_checked) != n_in) {
        PyErr_SetString(PyExc_ValueError, "too many ports");
        return -1;
    }
    self->fn = (generated_fn)PyLong_AsVoidPtr(fn);
    if (PyErr_Occurred()) return -1;
    self->n_in = n_in;
    self->n_res_used = n_out;
    for (Py_ssize_t i = 0; i < n_in; i++) {
        self->in_size[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(in_sizes, i));
        self->in_checked[i] = PyObject_IsTrue(PyTuple_GET_ITEM(in_checked, i));
        if (PyErr_Occurred()) return -1;
    }
    for (Py_ssize_t i = 0; i < n_out; i++) {
        self->out_size[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(out_sizes, i));
        if (PyErr_Occurred()) return -1;
    }
    self->arg = PyMem_Calloc(n_arg > 0 ? n_arg : 1, sizeof(double *));
    self->res = PyMem_Calloc(n_res > 0 ? n_res : 1, sizeof(double *));
    if (!self->arg || !self->res) {
        PyErr_NoMemory();
        return -1;
    }
    if (address_list(in_bufs, (void **)self->in_buf, n_in, "in_buffers") < 0) return -1;
    if (address_list(out_bufs, (void **)self->res, n_out, "out_buffers") < 0) return -1;
    self->iw = PyLong_AsVoidPtr(iw);
    self->w = PyLong_AsVoidPtr(w);
    if (PyErr_Occurred()) return -1;
    Py_INCREF(outputs);
    Py_INCREF(convert);
    Py_INCREF(keep);
    Py_INCREF(name);
    Py_INCREF(in_names);
    self->in_names = in_names;
    self->outputs = outputs;
    self->convert = convert;
    self->keep = keep;
    self->name = name;
    return 0;
}

static int overlaps_output(const Function *self, const char *p, Py_ssize_t bytes) {
    for (Py_ssize_t k = 0; k < self->n_res_used; k++) {
        const char *o = (const char *)self->res[k];
        if (p < o + 8 * self->out_size[k] && o < p + bytes) return 1;
    }
    return 0;
}

static int is_float64(const Py_buffer *view) {
    const char *f = view->format;
    return view->itemsize == 8 && f && (strcmp(f, "d") == 0 || strcmp(f, "<d") == 0 || strcmp(f, "=d") == 0);
}

/* Point arg[i] at input i; on failure set an exception and return -1. */
static int take_input(Function *self, Py_ssize_t i, PyObject *x, Py_buffer *view, PyObject **converted,
                      int check_finite) {
    *converted = NULL;
    int ok = PyObject_GetBuffer(x, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) == 0;
    if (ok && !is_float64(view)) {
        PyBuffer_Release(view);
        ok = 0;
    }
    if (!ok) {
        PyErr_Clear();
        *converted = PyObject_CallOneArg(self->convert, x);
        if (!*converted) return -1;
        if (PyObject_GetBuffer(*converted, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
        if (!is_float64(view)) {
            PyBuffer_Release(view);
            PyErr_Format(PyExc_TypeError, "%U: convert did not give float64 entries", self->name);
            return -1;
        }
    }
    Py_ssize_t n = view->len / 8;
    if (n != self->in_size[i]) {
        PyErr_Format(PyExc_ValueError, "%U: input %U must have %zd entries, got %zd", self->name,
                     PyTuple_GET_ITEM(self->in_names, i), self->in_size[i], n);
        PyBuffer_Release(view);
        return -1;
    }
    const double *p = view->buf;
    if (check_finite && self->in_checked[i]) {
        for (Py_ssize_t k = 0; k < n; k++) {
            if (!isfinite(p[k])) {
                PyObject *value = PyFloat_FromDouble(p[k]);
                PyErr_Format(PyExc_ValueError, "%U: input %U must be finite (entry %zd is %R)", self->name,
                             PyTuple_GET_ITEM(self->in_names, i), k, value);
                Py_XDECREF(value);
                PyBuffer_Release(view);
                return -1;
            }
        }
    }
    if (overlaps_output(self, (const char *)p, view->len)) {
        memcpy(self->in_buf[i], p, (size_t)view->len);
        p = self->in_buf[i];
    }
    self->arg[i] = p;
    return 0;
}

static PyObject *evaluate(Function *self, PyObject *const *args, Py_ssize_t nargs, int check_finite) {
    if (nargs != self->n_in) {
        PyErr_Format(PyExc_TypeError, "%U takes %zd inputs, got %zd", self->name, self->n_in, nargs);
        return NULL;
    }
    Py_buffer views[MAX_PORTS];
    PyObject *converted[MAX_PORTS];
    Py_ssize_t taken = 0;
    int rc = 0;
    for (; taken < nargs; taken++) {
        if (take_input(self, taken, args[taken], &views[taken], &converted[taken], check_finite) < 0) {
            Py_XDECREF(converted[taken]);
            rc = -1;
            break;
        }
    }
    if (rc == 0) rc = self->fn(self->arg, self->res, self->iw, self->w, 0) ? 1 : 0;
    for (Py_ssize_t i = 0; i < taken; i++) {
        PyBuffer_Release(&views[i]);
        Py_XDECREF(converted[i]);
    }
    if (rc < 0) return NULL;
    if (rc > 0) {
        PyErr_Format(PyExc_ArithmeticError, "generated function %U reported an error", self->name);
        return NULL;
    }
    Py_INCREF(self->outputs);
    return self->outputs;
}

static PyObject *Function_into(Function *self, PyObject *const *args, Py_ssize_t nargs) {
    return evaluate(self, args, nargs, 0);
}

static PyObject *Function_into_finite(Function *self, PyObject *const *args, Py_ssize_t nargs) {
    return evaluate(self, args, nargs, 1);
}

static PyMethodDef Function_methods[] = {
    {"into", (PyCFunction)(void (*)(void))Function_into, METH_FASTCALL,
     "Evaluate on the inputs; returns the output arrays (overwritten by the next call)."},
    {"into_finite", (PyCFunction)(void (*)(void))Function_into_finite, METH_FASTCALL,
     "As into, after checking that every input entry is finite (ValueError otherwise)."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject FunctionType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "capture_ctrl_fastcall.Function",
    .tp_basicsize = sizeof(Function),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "One generated function, called on buffers in place.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Function_init,
    .tp_dealloc = (destructor)Function_dealloc,
    .tp_methods = Function_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "capture_ctrl_fastcall",
                                    "Calls of generated functions on buffers in place.", -1, NULL, NULL, NULL, NULL,
                                    NULL};

PyMODINIT_FUNC PyInit_capture_ctrl_fastcall(void) {
    if (PyType_Ready(&FunctionType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&FunctionType);
    if (PyModule_AddObject(m, "Function", (PyObject *)&FunctionType) < 0) {
        Py_DECREF(&FunctionType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
