# Each target creates .venv on first use, so both work on a fresh machine.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test bench lint package-check clean

$(STAMP): pyproject.toml
	test -d $(VENV) || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	# numba compiles the fleet's and the tracker's kernels once and caches them, so no run waits for it
	$(BIN)/python -m usv_swarm.warm
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/usv-swarm run quickstart --out runs/quickstart

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python benchmarks/bench_sitl_fleet.py
	$(BIN)/python benchmarks/bench_codec.py
	$(BIN)/python benchmarks/bench_dataplane.py
	$(BIN)/python benchmarks/bench_dataplane_security.py
	$(BIN)/python benchmarks/bench_planner.py
	$(BIN)/python benchmarks/bench_modes.py
	$(BIN)/python benchmarks/bench_tracking.py
	$(BIN)/python benchmarks/bench_linkem.py
	$(BIN)/python benchmarks/bench_param_download.py
	PYTHONPATH=. $(BIN)/python benchmarks/bench_report.py

package-check: $(STAMP)
	$(BIN)/python .ci/check_package.py

lint: $(STAMP)
	$(BIN)/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info
