"""The sample-and-hold loop in compiled code (core/kernels/loop.c), for chunks of plant steps.

:class:`CompiledLoop` lays out, once per run, what the kernel ``cc_loop_run`` reads: the
plant's generated functions and numbers, the sensor's pre-drawn noise, the built-in
controller's generated functions, gains and network (either form), and the recorder's
arrays. Everything that changes lives in buffers shared with the Python objects (the
network's state, the held input, the recorder's rows), and :meth:`CompiledLoop.run` copies
the rest in and out around each chunk, so :func:`capture_ctrl.simulate._loop` can hand any
plant step to the Python loop (the reference) and back. The kernel stops before a step
that needs Python (a condition bound over its limit, a failing guard, a partition change,
the identified model at ``t_on``, a full store of the dual form) and after one whose state
fails its check. :class:`SpatialLoop` does the same for a spatial robot (``cc_loop3d_run``)
between two output samples, which Python records.
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import weakref

import numpy as np

from capture_ctrl_core import KERNELS

from . import controller as _controller
from .controller import Controller, ControlTerms
from .loop import (
    ERROR_EXPONENT,
    MAX_FACTOR,
    MAX_STEP_SAMPLES,
    MIN_FACTOR,
    MIN_STEP,
    SAFETY,
    FreeStats,
    LoopState,
    free_samples,
)
from .rfnn import RFNN, LowRankRFNN

__all__ = [
    "DECLINE",
    "DONE",
    "ERROR",
    "GUARD",
    "SMALL_STEP",
    "STATE",
    "CompiledLoop",
    "FreeKernel",
    "SpatialLoop",
    "check_layout",
    "default_loop",
    "runs_compiled",
    "runs_compiled3d",
]

#: cc_loop_run's results: the chunk ran; it stopped before step ``stop`` (Python runs it);
#: after it (its state failed the check); in it (a generated function failed); and
#: cc_free_run's: the step fell below its floor; a step's end failed the plant's guard.
DONE, DECLINE, STATE, ERROR, SMALL_STEP, GUARD = 0, 1, 2, 3, 4, 5

_L, _D, _P = ctypes.c_long, ctypes.c_double, ctypes.c_void_p


def _tables(text: str) -> dict[str, list[tuple[str, str, int]]]:
    """The layout tables of core/kernels/cc_kernels.h: ``CC_<NAME>_FIELDS`` -> ``[(C type,
    field, count)]`` in order (the one description of the kernels' structs)."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    out = {}
    for m in re.finditer(r"#define CC_(\w+)_FIELDS\(F, A\)((?:[^\n]*\\\n)*[^\n]*)", text):
        fields = re.findall(r"\b([FA])\(([^,()]+),\s*(\w+)(?:,\s*(\d+))?\)", m.group(2))
        out[m.group(1).lower()] = [(t.strip(), name, int(k or 1)) for _, t, name, k in fields]
    return out


#: Read once: the header that the compiled library was built from holds the same tables
#: (its copy in the cache folder is checked by hash; the offsets are checked on loading).
TABLES = _tables((KERNELS / "cc_kernels.h").read_text())


def _layout(table: str, structs: dict) -> list:
    """ctypes ``_fields_`` of a table: scalars by C type, pointers as ``void *``, nested
    structs from ``structs``, arrays as ctypes arrays."""
    kinds = {"long": _L, "double": _D, **structs}
    out = []
    for t, name, count in TABLES[table]:
        if t not in kinds and not (t.endswith("*") or t == "cc_generated"):
            raise TypeError(f"cc_kernels.h: field {name} of CC_{table.upper()}_FIELDS has type {t!r}, which has no "
                            "ctypes mirror here")  # fmt: skip
        kind = kinds.get(t, _P)  # a pointer or a function pointer: void *
        out.append((name, kind * count if count > 1 else kind))
    return out


class _Fun(ctypes.Structure):
    """cc_kernels.h's ``cc_fun``: a generated function and its work buffers."""

    _fields_ = _layout("fun", {})


class _Dual(ctypes.Structure):
    """loop.c's ``cc_dual``: an :class:`~capture_ctrl.rfnn.RFNN`'s stored terms and numbers."""

    _fields_ = _layout("dual", {})

    def load(self, net: RFNN) -> None:
        """Point at ``net``'s arrays (they grow or compact in Python) and copy its numbers in."""
        self.mu, self.c, self.born = net._mu.ctypes.data, net._c.ctypes.data, net._log_born.ctypes.data
        self.cap, self.start, self.len, self.s = net._mu.shape[1], net._start, net._len, net.s
        self.scale, self.log_decay, self.norm2 = net._scale, net._log_decay, net._norm2
        self.gain, self.leakage, self.max_norm, self.log_prune = (net.gain, net.leakage, net.max_norm,
                                                                  float(np.log(RFNN.PRUNE)))  # fmt: skip

    def store(self, net: RFNN) -> None:
        """Copy the numbers the kernel changed back into ``net``."""
        net._start, net._len = self.start, self.len
        net._scale, net._log_decay, net._norm2 = self.scale, self.log_decay, self.norm2


#: The recorder's arrays the kernel writes, in cc_loop's order (loop.c's names -> SimResult's).
_RECORDED = {"t": "t", "q": "q", "qd": "qd", "X": "X", "X_dot": "X_dot", "X_d": "X_d", "tau": "tau",
             "closure": "closure", "inv": "invariants", "u_model": "u_model", "u_rfnn": "u_rfnn", "u_mu": "u_mu",
             "w_norm": "w_norm", "bound": "rfnn_err_bound"}  # fmt: skip


class _LoopSpec(ctypes.Structure):
    """cc_kernels.h's ``cc_loop`` (CC_LOOP_FIELDS), field by field."""

    _fields_ = _layout("loop", {"cc_fun": _Fun, "cc_dual": _Dual})


def _fun(fn) -> _Fun:
    return _Fun(*fn.native())


class _Terms:
    """The held terms of eq. 34 (:class:`~capture_ctrl.controller.ControlTerms`) as the
    buffers ``u_model``, ``u_rfnn``, ``u_mu``, ``bound`` of a spec (n outputs)."""

    def __init__(self, spec, n: int):
        self.a = {k: np.zeros(n) for k in ("u_model", "u_rfnn", "u_mu", "bound")}
        for k, v in self.a.items():
            setattr(spec, k, v.ctypes.data)

    def load(self, spec, terms: ControlTerms | None) -> None:
        spec.has_terms, spec.has_bound = int(terms is not None), int(terms is not None and terms.rfnn_bound is not None)
        if terms is not None:
            for k, v in (("u_model", terms.model), ("u_rfnn", terms.rfnn), ("u_mu", terms.mu)):
                self.a[k][:] = v if v.size else 0.0
            if terms.rfnn_bound is not None:
                self.a["bound"][:] = terms.rfnn_bound
            spec.w_norm = terms.w_norm

    def store(self, spec, terms: ControlTerms | None) -> ControlTerms | None:
        if not spec.has_terms:
            return terms
        a = self.a
        return ControlTerms(model=a["u_model"].copy(), rfnn=a["u_rfnn"].copy(), mu=a["u_mu"].copy(),
                            w_norm=spec.w_norm, rfnn_bound=a["bound"].copy() if spec.has_bound else None)  # fmt: skip


def _noise_in(spec, sensor, periods: int, noisy: bool) -> None:
    """The next ``periods`` rows of the sensor's noise (not consumed until the kernel has)."""
    noise = sensor.noise(periods) if noisy else None
    spec.noise = noise.ctypes.data if noise is not None else None
    spec.noise_rows, spec.noise_used = (0 if noise is None else noise.shape[0]), 0


def _memory_in(net, buf: np.ndarray) -> int:
    """The network's memberships of the last sample (recurrence) into ``buf``; whether it has them."""
    if net._prev is None:
        return 0
    buf[:] = net._prev.ravel()
    return 1


def _memory_out(net, buf: np.ndarray, have: int) -> None:
    if have:
        net._prev = buf.reshape(net.centres.shape).copy()


def runs_compiled(ctrl) -> bool:
    """Whether the kernel can run the control periods of ``ctrl``: the built-in controller
    with either network or none, no trace.

    Parameters
    ----------
    ctrl : Controller or None
        The run's controller (None: free motion).
    """
    if ctrl is None:
        return True
    if type(ctrl) is not Controller or ctrl.trace is not None:
        return False
    return ctrl.rfnn is None or type(ctrl.rfnn) in (LowRankRFNN, RFNN)


class CompiledLoop:
    """The kernel's view of a :class:`~capture_ctrl.simulate.Scenario` and its recorder.

    Parameters
    ----------
    sc : capture_ctrl.simulate.Scenario
    rec : capture_ctrl.simulate._Recorder
        The recorder whose arrays the kernel writes.
    """

    def __init__(self, sc, rec):
        model, sim, c = sc.model, sc.config.simulation, sc.config.controller
        check_layout(model.library)
        self._run = model.library.symbol("cc_loop_run")
        self._run.argtypes, self._run.restype = [_P, _L, _L], ctypes.c_int
        n, L = model.n, _LoopSpec()
        self.sc, self.rec, self.spec = sc, rec, L
        self.x, self.tau, self.h = np.zeros(2 * n), np.zeros(n), np.zeros(1)
        outputs = model.fn("outputs")
        L.n, L.nf, L.nx, L.nmf = n, model.n_f, 6, len(c.centres)
        L.n_weld, L.n_inv = (int(np.prod(s)) for s in outputs.out_shapes[2:4])
        L.n_chain_guards = int(np.prod(model.fn("chain_guards").out_shapes[0]))
        L.step, L.outputs, L.chain_guards = (_fun(model.fn(k)) for k in ("step", "outputs", "chain_guards"))
        self._keep = [sc.plant.model.p, sc.plant.d]
        L.p, L.d = (a.ctypes.data for a in self._keep)
        last = sim.t_end - sc.n_steps * sim.dt
        L.dt, L.h_last, L.n_steps, L.n_sub, L.n_samp = sim.dt, last, sc.n_steps, sc.n_sub, sc.n_samp
        L.max_condition, L.max_closure, L.max_position, L.max_rate = (sim.max_condition, sim.max_closure,
                                                                        sim.max_position, sim.max_rate)  # fmt: skip
        L.x, L.tau, L.h = self.x.ctypes.data, self.tau.ctypes.data, self.h.ctypes.data
        L.t_on, L.switch_bound, L.period = c.t_on, _controller.PARTITION_SWITCH, c.period
        L.check_partition = int(model.structure.n_constraints > 0)
        ref = sc.reference
        self._ref = [np.ascontiguousarray(ref.X0, dtype=float), np.ascontiguousarray(ref.move, dtype=float)]
        L.X0, L.move = (a.ctypes.data for a in self._ref)
        L.move_t0, L.move_T = ref.t0, ref.T
        self.terms = _Terms(L, model.n_f)
        for name, array in _RECORDED.items():
            setattr(L, "r_" + name, rec.a[array].ctypes.data)
        L.rows_cap = rec.a["t"].shape[0]
        self._ctrl: object = False  # the controller the spec holds (False: none bound yet)
        self._free: FreeKernel | None = None

    def free(self, st, plant, clock, i0: int, i1: int, stats: FreeStats, record) -> None:
        """A free phase in the kernel ``cc_free_run`` (:meth:`FreeKernel.run`).

        Parameters
        ----------
        st : capture_ctrl.loop.LoopState
        plant : Plant
        clock : Schedule
        i0, i1 : int
        stats : FreeStats
        record : callable
            ``record(t, x)``.
        """
        if self._free is None:
            self._free = FreeKernel(self.sc.model, self.sc.plant.model.p, self.sc.plant.d, 2, self.sc.config.simulation,
                                    "chain_guards")  # fmt: skip
            self._record = self.sc.model.library.symbol("cc_loop_record")
            self._record.argtypes, self._record.restype = [_P, _L, _P, _P], _L

        def many(ts: np.ndarray, xs: np.ndarray) -> int:  # the recorder in compiled code (cc_loop_record)
            L, rec = self.spec, self.rec
            self.tau[:], L.rows, L.last_t = st.tau, rec.n, rec.last_t
            self.terms.load(L, st.terms)
            try:
                return self._record(ctypes.addressof(L), len(ts), ts.ctypes.data, xs.ctypes.data)
            finally:
                rec.n, rec.last_t = L.rows, L.last_t

        self._free.run(st, plant, clock, i0, i1, stats, record, many)

    def _bind(self, ctrl: Controller | None, identify: bool) -> None:
        """The controller's part of the spec, when it changed."""
        L = self.spec
        L.identify_at_t_on = int(identify)
        if ctrl is self._ctrl:
            return
        self._ctrl = ctrl
        if ctrl is None:
            L.ctrl = 0
            return
        if not runs_compiled(ctrl):  # the kernel runs the free motion, Python the control periods
            L.ctrl = 2
            return
        m = ctrl.model
        L.ctrl, L.redundant, L.use_rfnn = 1, int(ctrl.redundant), int(ctrl.rfnn is not None)
        law, cm = m.fn("control_law"), m.fn("ctrl_model")
        L.ctrl_model, L.control_law = _fun(cm), _fun(law)
        L.n_ctrl_out, L.n_ctrl_guards = len(cm.out_shapes), int(np.prod(cm.out_shapes[-1]))
        keep = {"p_ctrl": m.p, "partition": ctrl._default, "settings": ctrl._settings, "q_capture": ctrl.q_capture,
                "independent": np.asarray(m.independent, dtype=np.int64)}  # fmt: skip
        L.pd_M = L.pd_H = L.pd_P = None
        if ctrl.pd_gain is not None:  # square: [M_X, H_X]; redundant: [M_X, h_X, M_X^#, N_M] at the capture pose
            keep["pd_M"], keep["pd_H"] = (np.ravel(g, order="F") for g in ctrl.pd_gain[:2])
            if ctrl.redundant:
                keep["pd_P"], L.pd_scale = np.ravel(ctrl.pd_gain[2], order="F"), ctrl.settings.model_scale
        net = ctrl.rfnn
        L.dual = int(isinstance(net, RFNN))
        if net is not None:
            self.mu_prev = np.zeros(net.centres.size)
            keep.update(centres=net.centres, widths=net.widths, mu_prev=self.mu_prev)
            if isinstance(net, LowRankRFNN):
                keep["net"] = net.buffer
            L.recurrence = net.recurrence
        keep = {k: np.ascontiguousarray(v, dtype=np.int64 if k == "independent" else float) for k, v in keep.items()}
        for k, v in keep.items():
            setattr(L, k, v.ctypes.data)
        self._keep_ctrl = keep
        if isinstance(net, LowRankRFNN) and keep["net"] is not net.buffer:
            raise RuntimeError("the network's buffer must be C-contiguous float64 (the kernel updates it in place)")

    def usable(self, st) -> bool:
        """Whether the kernel can run the next steps: not while the controller holds
        another partition than the robot's own (Python returns it when it can), nor
        after ``t_on`` for a controller the kernel does not run.

        Parameters
        ----------
        st : capture_ctrl.loop.LoopState
            The loop's state (time, controller).
        """
        ctrl = st.ctrl
        if ctrl is None or not runs_compiled(ctrl):
            return ctrl is None or st.t < self.sc.config.controller.t_on - 1e-12
        return np.array_equal(ctrl._part, ctrl._default)

    def run(self, st, i0: int, i1: int) -> int:
        """Steps ``i0 .. i1 - 1`` in the kernel, from and back into ``st`` and the recorder.

        Parameters
        ----------
        st : capture_ctrl.loop.LoopState
            The loop's state, updated in place (also when a signal's exception arrives).
        i0, i1 : int
            The plant steps.

        Returns
        -------
        int
            :data:`DONE`, :data:`DECLINE`, :data:`STATE` or :data:`ERROR`; ``spec.stop``
            is the step where it stopped.
        """
        L, sc, rec, ctrl = self.spec, self.sc, self.rec, st.ctrl
        self._bind(ctrl, sc.identified and ctrl is None)
        self.x[:], self.tau[:], L.t, L.rows, L.last_t = st.x, st.tau, st.t, rec.n, rec.last_t
        self.terms.load(L, st.terms)
        net = ctrl.rfnn if L.ctrl == 1 else None
        dual = net if L.dual and net is not None else None
        if net is not None:
            L.have_prev = _memory_in(net, self.mu_prev)
        if dual is not None:
            L.dnet.load(dual)
        _noise_in(L, sc.sensor, (i1 - i0) // sc.n_sub + 2, sc.sensor.noisy and L.ctrl == 1)
        try:
            return self._run(ctypes.addressof(L), i0, i1)
        finally:  # also when a signal's exception arrives as the call returns: keep what the kernel did
            rec.n, rec.last_t = L.rows, L.last_t
            st.x, st.tau, st.t = self.x.copy(), self.tau.copy(), L.t
            sc.sensor.consume(L.noise_used)
            st.terms = self.terms.store(L, st.terms)
            if net is not None:
                _memory_out(net, self.mu_prev, L.have_prev)
            if dual is not None:
                L.dnet.store(dual)


def default_loop() -> str:
    """``simulate``'s loop when none is given: ``$CAPTURE_CTRL_LOOP`` if set (a sweep's
    workers inherit it), else ``"compiled"``."""
    return os.environ.get("CAPTURE_CTRL_LOOP", "compiled")


class _SpatialSpec(ctypes.Structure):
    """cc_kernels.h's ``cc_loop3d`` (CC_LOOP3D_FIELDS), field by field."""

    _fields_ = _layout("loop3d", {"cc_fun": _Fun, "cc_dual": _Dual})


def runs_compiled3d(ctrl) -> bool:
    """Whether the kernel can run the control periods of a spatial controller: no trace.

    Parameters
    ----------
    ctrl : SpatialController or None
        The run's controller (None: free motion).
    """
    if ctrl is None:
        return True
    from .controller3d import SpatialController

    return type(ctrl) is SpatialController and ctrl.trace is None and all(type(n) in (LowRankRFNN, RFNN)
                                                                          for n in ctrl.networks)  # fmt: skip


def _offsets(spec) -> list[int]:
    """Each field's offset in ``spec`` (an array's per element), in table order."""
    out = []
    for name, kind in spec._fields_:
        base = getattr(spec, name).offset
        n = getattr(kind, "_length_", 1)
        step = ctypes.sizeof(kind) // n
        out += [base + i * step for i in range(n)]
    return out


def _first_difference(compiled: list[str], mirror: list[str]) -> str:
    """Where two lists of field names first differ, or "the offsets" when they agree."""
    for i in range(max(len(compiled), len(mirror))):
        a, b = (names[i] if i < len(names) else "none" for names in (compiled, mirror))
        if a != b:
            return f"field {i} ({a} compiled, {b} here)"
    return "the offsets"


#: The libraries (their ctypes handles) whose layout was checked.
_LAYOUT_CHECKED: weakref.WeakSet = weakref.WeakSet()


def check_layout(library) -> None:
    """Check the ctypes mirrors against the compiled kernels field by field: the names in
    order (``cc_*_fields``), every offset (``cc_*_offsets``) and each struct's size.

    Parameters
    ----------
    library : Library
        A loaded model library.

    Raises
    ------
    RuntimeError
        A mirror that does not match (a header and a library of different versions).
    """
    if library.handle in _LAYOUT_CHECKED:  # once per loaded library (a run checks at its start)
        return
    for table, spec in (("fun", _Fun), ("dual", _Dual), ("loop", _LoopSpec), ("loop3d", _SpatialSpec),
                        ("free", _FreeSpec)):  # fmt: skip
        names, offsets = library.symbol(f"cc_{table}_fields"), library.symbol(f"cc_{table}_offsets")
        names.restype, offsets.restype, offsets.argtypes = ctypes.c_char_p, _L, [ctypes.POINTER(_L)]
        compiled = names().decode().rstrip(",").split(",")
        mirror = [name for name, _ in spec._fields_]
        expected = _offsets(spec)
        got = (_L * (len(expected) + 256))()
        n = offsets(got)
        if compiled != mirror or list(got[:n]) != expected:
            where = _first_difference(compiled, mirror)
            raise RuntimeError(f"the compiled cc_{table} and its mirror differ at {where}: the header and the library "
                               "are of different versions; rebuild with `capture-ctrl generate --force`")  # fmt: skip
    for symbol, spec in (("cc_loop_size", _LoopSpec), ("cc_loop3d_size", _SpatialSpec), ("cc_free_size", _FreeSpec)):
        size = library.symbol(symbol)
        size.restype = _L
        if size() != ctypes.sizeof(spec):
            raise RuntimeError(f"the compiled {symbol}() is {size()} bytes, {spec.__name__} {ctypes.sizeof(spec)}")
    _LAYOUT_CHECKED.add(library.handle)


class SpatialLoop:
    """The kernel ``cc_loop3d_run``'s view of a spatial run (simulate3d.simulate_spatial):
    plant steps and control periods between two output samples; Python records.

    Parameters
    ----------
    model : SpatialModel
        The plant's model.
    ctrl : SpatialController or None
        A controller :func:`runs_compiled3d` accepts.
    sensor : Sensor
    config : SpatialConfig
    ref : (18,) array
        The plant's task reference attitudes.
    d : (n_dist,) array
        The plant-only disturbance.
    n_sub : int
        Plant steps per control period.
    """

    def __init__(self, model, ctrl, sensor, config, ref, d, n_sub: int):
        from .controller3d import CHART_LIMIT, SUBSYSTEMS

        sim, c = config.simulation, config.controller
        lib = model.library
        check_layout(lib)
        self._run = lib.symbol("cc_loop3d_run")
        self._run.argtypes, self._run.restype = [_P, _L, _L], ctypes.c_int
        L = self.spec = _SpatialSpec()
        self.ctrl, self.sensor, self.n_sub = ctrl, sensor, n_sub
        nx = 12
        self.x, self.tau, self.h = np.zeros(model.nq + model.nv), np.zeros(model.nv), np.zeros(1)
        L.nq, L.nv, L.nx, L.nmf, L.nsub = model.nq, model.nv, nx, len(c.centres), len(SUBSYSTEMS)
        L.step, L.task_plant = _fun(model.fn("step")), _fun(model.fn("task"))
        keep = {"c": model.c, "d": d, "ref": ref}
        L.dt, L.max_rate, L.max_condition, L.chart_limit = sim.dt, sim.max_rate, sim.max_condition, CHART_LIMIT
        L.period, L.t_on, L.ctrl, L.n_sub = c.period, c.t_on, int(ctrl is not None), n_sub
        L.x, L.tau, L.h = self.x.ctypes.data, self.tau.ctypes.data, self.h.ctypes.data
        self.terms = _Terms(L, nx)
        if ctrl is not None:
            own = ctrl.model
            L.task, L.control_law = _fun(own.fn("task")), _fun(own.fn("control_law"))
            ref_c = ctrl.reference
            keep.update(ref_ctrl=ctrl.ref, c_ctrl=own.c, settings=ctrl._settings, q_capture=ctrl.q_capture,
                        frozen=ctrl._frozen, X0=ref_c.X0, move=ref_c.move)  # fmt: skip
            L.move_t0, L.move_T, L.use_rfnn = ref_c.t0, ref_c.T, int(bool(ctrl.networks))
            self.mu_prev = [np.zeros(12 * len(c.centres)) for _ in SUBSYSTEMS]
            if ctrl.networks:
                net = ctrl.networks[0]
                keep.update(centres=net.centres, widths=net.widths)
                L.recurrence = net.recurrence
                L.dual = int(isinstance(net, RFNN))
                for s, n in enumerate(ctrl.networks):
                    L.mu_prev[s] = self.mu_prev[s].ctypes.data
                    if not L.dual:
                        L.net[s] = n.buffer.ctypes.data
        self._keep = {k: np.ascontiguousarray(v, dtype=float) for k, v in keep.items()}
        for k, v in self._keep.items():
            setattr(L, k, v.ctypes.data)

    def run(self, st: LoopState, k0: int, k1: int) -> int:
        """Steps ``k0 .. k1 - 1`` from and back into ``st`` (``x``, ``tau``, ``terms``, ``t``).

        Parameters
        ----------
        st : LoopState
            The loop's state, updated in place (also when a signal's exception arrives).
        k0, k1 : int
            The plant steps.

        Returns
        -------
        int
            As :meth:`CompiledLoop.run`.
        """
        L, ctrl = self.spec, self.ctrl
        self.x[:], self.tau[:], L.t = st.x, st.tau, st.t
        self.terms.load(L, st.terms)
        nets = ctrl.networks if ctrl is not None else []
        for s, net in enumerate(nets):
            L.have_prev[s] = _memory_in(net, self.mu_prev[s])
            if L.dual:
                L.dnet[s].load(net)
        _noise_in(L, self.sensor, (k1 - k0) // self.n_sub + 2, self.sensor.noisy and ctrl is not None)
        try:
            return self._run(ctypes.addressof(L), k0, k1)
        finally:
            st.x, st.tau, st.t = self.x.copy(), self.tau.copy(), L.t
            self.sensor.consume(L.noise_used)
            st.terms = self.terms.store(L, st.terms)
            for s, net in enumerate(nets):
                _memory_out(net, self.mu_prev[s], L.have_prev[s])
                if L.dual:
                    L.dnet[s].store(net)


class _FreeSpec(ctypes.Structure):
    """cc_kernels.h's ``cc_free`` (CC_FREE_FIELDS), field by field."""

    _fields_ = _layout("free", {"cc_fun": _Fun})


class FreeKernel:
    """The kernel ``cc_free_run``'s view of a run's free phases: the same steps and samples
    as :func:`capture_ctrl.loop.free_phase`, in compiled code (either dimension).

    Parameters
    ----------
    model : Model
        The plant's model (its generated ``free_step`` and ``dense``).
    p, d : arrays
        The plant's numbers and disturbance.
    n_pos : int
        Leading coordinates of the state bounded by ``max_position`` (planar 2, spatial 0).
    sim : SimSettings
    guards : str, optional
        The generated function ``(x, p) -> bounds`` that each step's end must keep below
        ``max_condition`` (planar ``chain_guards``; the plant's ``guard`` raises the error).
    """

    #: Samples per call: one step's (a signal is handled between calls).
    BUFFER = MAX_STEP_SAMPLES + 1

    def __init__(self, model, p: np.ndarray, d: np.ndarray, n_pos: int, sim, guards: str | None = None):
        check_layout(model.library)
        self._run = model.library.symbol("cc_free_run")
        self._run.argtypes, self._run.restype = [_P], ctypes.c_int
        S = self.spec = _FreeSpec()
        nx = model.nq + model.nv
        self.x, self.tau = np.zeros(nx), np.zeros(model.nv)
        self.tol = np.array([sim.rtol, sim.atol])
        self.h, self.theta = np.zeros(1), np.zeros(1)
        self.s_t, self.s_x = np.zeros(self.BUFFER), np.zeros((self.BUFFER, nx))
        self._keep = [np.ascontiguousarray(p, dtype=float), np.ascontiguousarray(d, dtype=float)]
        S.nx, S.nq, S.n_pos = nx, model.nq, n_pos
        S.free_step, S.dense = _fun(model.fn("free_step")), _fun(model.fn("dense"))
        if guards is not None:  # the plant's guard function (x, p) -> bounds, at each step's end
            g = model.fn(guards)
            S.guards, S.n_guards, S.max_condition = _fun(g), math.prod(g.out_shapes[0]), sim.max_condition
        S.p, S.d = (a.ctypes.data for a in self._keep)
        S.tau, S.tol, S.x = self.tau.ctypes.data, self.tol.ctypes.data, self.x.ctypes.data
        S.h_buf, S.theta_buf = self.h.ctypes.data, self.theta.ctypes.data
        S.s_t, S.s_x, S.s_cap = self.s_t.ctypes.data, self.s_x.ctypes.data, self.BUFFER
        S.max_position, S.max_rate, S.min_step = sim.max_position, sim.max_rate, MIN_STEP
        S.safety, S.min_factor, S.max_factor, S.exponent = SAFETY, MIN_FACTOR, MAX_FACTOR, ERROR_EXPONENT
        S.max_steps = 200  # step attempts per call at most

    def run(self, st: LoopState, plant, clock, i0: int, i1: int, stats: FreeStats, record, many=None) -> None:
        """:func:`capture_ctrl.loop.free_phase` in the kernel (the same arguments; ``many(ts,
        xs) -> count`` records samples in compiled code, up to one that ``record`` then takes
        to raise its error).

        Parameters
        ----------
        st : LoopState
        plant : Plant
            Raises the error of a state that fails its check.
        clock : Schedule
        i0, i1 : int
        stats : FreeStats
        record : callable
            ``record(t, x)`` of each sample.
        many : callable, optional
            ``many(ts, xs) -> int``: the samples recorded (or -1: a generated function failed).
        """
        from .errors import SimulationError

        S = self.spec
        self.x[:], self.tau[:] = st.x, st.tau
        S.dt, S.n_samp, S.i1 = clock.dt, clock.n_samp, i1
        S.t, S.t1 = st.t, (clock.t_end if i1 > clock.n_steps else i1 * clock.dt)
        S.next = free_samples(clock, i0, i1).start
        S.h, S.after_reject = (stats.h if stats.h > 0 else clock.n_samp * clock.dt), 0
        S.h_max = MAX_STEP_SAMPLES * clock.n_samp * clock.dt
        S.accepted = S.rejected = 0
        result = DECLINE
        try:
            while result == DECLINE:
                result = self._run(ctypes.addressof(S))
                done = many(self.s_t[: S.s_len], self.s_x[: S.s_len]) if many is not None and S.s_len else 0
                if done < 0:
                    result = ERROR
                    break
                for k in range(done, S.s_len):  # what the compiled recorder declined: its error, raised here
                    record(float(self.s_t[k]), self.s_x[k].copy())
        finally:  # also when a signal's exception or a recorder's error arrives: keep what the kernel did
            st.x, st.t = self.x.copy(), S.t
            stats.accepted += S.accepted
            stats.rejected += S.rejected
            stats.h = S.h
        if result == STATE:
            plant.check(st.t, st.x)  # raises its error
        if result == GUARD:
            plant.guard(st.t, st.x)  # raises its error
        if result == SMALL_STEP:
            raise SimulationError(f"t = {st.t:.4f} s: the error-controlled step fell below {MIN_STEP:g} s (error "
                                  f"norm {S.error:.3g}): the free motion is too stiff for simulation.rtol and atol; "
                                  "try simulation.integrator = 'rk4'")  # fmt: skip
        if result == ERROR:
            raise SimulationError(
                f"t = {st.t:.4f} s: a generated function reported an error in the compiled free phase"
            )
