# The two commands: `make run` (main job) and `make test`. Both create .venv if it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
OUT    ?= runs

.PHONY: run test test-fast bench lab strip venv clean sweep

# The pinned environment goes in with uv (from PyPI, through the venv's own pip): it installs the same
# pinned wheels as pip in 24 s instead of 57 s on this machine, byte-compiled as pip leaves them.
UV_VERSION := 0.13.15
UV         := $(BIN)/python -m uv pip install --quiet --python $(BIN)/python

$(STAMP): environment/requirements.txt environment/requirements-dev.txt lib/pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check uv==$(UV_VERSION)
	$(UV) --compile-bytecode -r environment/requirements.txt -r environment/requirements-dev.txt
	$(UV) --no-deps -e lib
	touch $(STAMP)

venv: $(STAMP)

run: $(STAMP)
	$(BIN)/python -m regen_suspension.workflow.batch --out $(OUT)

# a papermill sweep of a chapter notebook: make sweep SPEC=notebooks/sweeps/ch4_efficiency.yaml [WORKERS=2]
sweep: $(STAMP)
	@test -n "$(SPEC)" || { echo "usage: make sweep SPEC=notebooks/sweeps/<spec>.yaml [WORKERS=N]" >&2; exit 2; }
	$(BIN)/python -m regen_suspension.workflow.papermill_sweep $(SPEC) $(if $(WORKERS),--workers $(WORKERS),)

strip: $(STAMP)
	$(BIN)/python -m regen_suspension.workflow.batch --strip

# both cores: the chapter notebooks (and the tests that read their run) in one worker, in order; every other test on
# whichever worker is free; the 15 slowest tests are listed at the end (the suite's budget is 8 minutes)
test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 --dist loadgroup --durations=15

# the fast tier for day-to-day work: everything but the tests marked slow (notebooks, batch, browser)
test-fast: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 -m "not slow"

bench: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m regen_suspension.workflow.bench --out $(OUT)/bench.json

lab: $(STAMP)
	$(BIN)/jupyter lab notebooks $(if $(filter 0,$(shell id -u)),--allow-root,)

clean:
	rm -rf $(OUT) .pytest_cache
