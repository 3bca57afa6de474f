# capture_ctrl: `make demo` runs the paper's scenario end to end, `make test` the tests.
# Each target sets up its own virtual environment (.venv) with only Python and a C compiler.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
RESULTS ?= results

.PHONY: all demo test test-all generate build bench bench-robots bench-identification bench-longrun bench-partition bench-plan ablation sweep sweep-plan lint docs clean help

all: demo

help:
	@echo "make demo      venv + install + generate + every controller on the paper scenario + a planned capture"
	@echo "               (issue 39) + figures + report, then the spatial example (two 6-joint arms) + its figures"
	@echo "make test      venv + install + generate + mypy + pytest on 2 workers, without the tests marked slow (< 6 min)"
	@echo "make test-all  the same with the slow tests (200 s runs, Dask clusters, every controller on every robot)"
	@echo "make generate  derive (SymPy) -> C (CasADi) -> shared library, cached in generated/"
	@echo "make bench     benchmark suite -> bench/results.json"
	@echo "make bench-robots          the example robots drawn, cold generation time per robot -> docs/img/robots.png"
	@echo "make bench-identification  identification over noise, window, controllers -> docs/identification_results.md"
	@echo "make bench-longrun         200 s runs, per-period time of both networks, the C export -> bench/longrun.md"
	@echo "make bench-plan            planned captures as the soft grip's weight changes, against waiting -> docs/plan_front.md"
	@echo "make bench-partition       the paper's 20 s free motion, fixed partition vs the plant -> docs/img/free_motion_energy.png"
	@echo "make ablation  scenario x controller table and tuning search -> results/ablation/"
	@echo "make sweep     example Monte Carlo campaign on Dask -> results/sweep/"
	@echo "make sweep-plan planned against waiting capture under errors in the target's estimate -> results/sweep-plan/"
	@echo "make docs      the API documentation site from the numpydoc docstrings (Sphinx) -> build/docs/index.html"
	@echo "make clean     remove the venv, generated/ build, results/"

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	@echo "installing capture_ctrl and its dependencies into $(VENV) (once; a few minutes on a fresh machine)"
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[test,bench,docs]"
	@touch $(STAMP)
	@echo "installed; the next step builds the compiled dynamics of the paper's robot (about 10 s, cached)"

generate build: $(STAMP)
	$(VENV)/bin/capture-ctrl generate

demo: generate
	$(VENV)/bin/capture-ctrl compare --out-dir $(RESULTS) --force
	@mkdir -p $(RESULTS)/planned
	$(VENV)/bin/capture-ctrl plan --out $(RESULTS)/planned/plan.npz --force
	$(VENV)/bin/capture-ctrl simulate --plan $(RESULTS)/planned/plan.npz --out $(RESULTS)/planned/run.npz --force
	$(VENV)/bin/capture-ctrl plot --results $(RESULTS)
	$(VENV)/bin/capture-ctrl report --results $(RESULTS)
	@mkdir -p $(RESULTS)/spatial
	$(VENV)/bin/capture-ctrl simulate --config spatial-dual --out $(RESULTS)/spatial/run.npz --force
	$(VENV)/bin/capture-ctrl plot $(RESULTS)/spatial/run.npz --out $(RESULTS)/spatial/figures
	$(VENV)/bin/capture-ctrl show $(RESULTS)/spatial/run.npz
	@echo "report: $(RESULTS)/report.md (and .html); figures: $(RESULTS)/figures/; spatial: $(RESULTS)/spatial/"

PYTEST := $(PY) -m pytest -n 2 --dist loadfile

test: generate
	$(PY) -m mypy
	$(PYTEST) -m "not slow"

test-all: generate
	$(PY) -m pip install --quiet -e ".[robots]"  # the real-arm example's UR10 (example-robot-data, ~130 MB)
	$(PYTEST)

bench: generate
	$(PY) bench/run.py

bench-robots: generate
	$(PY) bench/robots.py

bench-identification: generate
	$(PY) bench/identification.py

bench-longrun: generate
	$(PY) bench/longrun.py

bench-plan: generate
	$(PY) bench/plan_front.py

bench-partition: generate
	$(PY) bench/free_motion_energy.py

ablation: generate
	$(PY) bench/ablation.py --out-dir $(RESULTS)/ablation

sweep: generate
	$(VENV)/bin/capture-ctrl sweep --config configs/sweep.toml --out $(RESULTS)/sweep

sweep-plan: generate
	mkdir -p $(RESULTS)/sweep-plan
	test -f $(RESULTS)/sweep-plan/plan.npz || $(VENV)/bin/capture-ctrl plan --out $(RESULTS)/sweep-plan/plan.npz
	$(VENV)/bin/capture-ctrl sweep --config configs/sweep-plan.toml --plan $(RESULTS)/sweep-plan/plan.npz \
		--out $(RESULTS)/sweep-plan

docs: generate
	$(VENV)/bin/sphinx-build -q --keep-going -b html docs build/docs -d build/doctrees
	@echo "wrote build/docs/index.html"

lint: $(STAMP)
	$(PY) -m pip install --quiet "ruff>=0.5"
	$(VENV)/bin/ruff check src core codegen tests bench
	$(VENV)/bin/ruff format --check src core codegen tests bench

clean:
	rm -rf $(VENV) $(RESULTS) generated/*/ generated/*.so generated/*.c generated/*.json generated/.build.lock build/docs build/doctrees
