# Finds a Python >= 3.12 (drake 1.58 needs it), only when .venv is made: $(PYTHON) if given, else the
# first of python3.13, python3.12, python3 on PATH, else a pyenv install.
VENV ?= .venv
PY_OK = import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)
ifeq ($(origin PYTHON),undefined)
PYTHON = $(shell for p in python3.13 python3.12 python3 \
	$$(pyenv root 2>/dev/null)/versions/3.1[2-9]*/bin/python3; do \
	  command -v $$p >/dev/null 2>&1 && PYENV_VERSION= $$p -c '$(PY_OK)' 2>/dev/null && { echo $$p; break; }; \
	done)
endif
VPY = $(VENV)/bin/python
STAMP = $(VENV)/.installed

# Offline models (as .ci/run does): DRAKE_PBDS_MODELS_DIR if set, else
# ../shared/drake_models if it exists.
ifeq ($(DRAKE_PBDS_MODELS_DIR),)
SHARED_MODELS := $(wildcard $(abspath ..)/shared/drake_models)
ifneq ($(SHARED_MODELS),)
export DRAKE_PBDS_MODELS_DIR := $(SHARED_MODELS)
endif
endif
export MPLBACKEND ?= Agg

.PHONY: test test-heavy test-fast fuzz venv demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "error: no Python >= 3.12 found; set PYTHON=/path/to/python3.12" >&2; exit 1; }
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test,cluster,learn]'
	@touch $@

# Both cores, one test file per worker at a time (a file's module fixtures are built once)
JOBS ?= 2
test: $(STAMP)
	$(VPY) -m pytest -q -n $(JOBS) --dist loadfile -m "not heavy"

# Everything, the heavy checks too (benchmark --compare, Ray campaigns, every variant)
test-heavy: $(STAMP)
	$(VPY) -m pytest -q -n $(JOBS) --dist loadfile

# Everything but the closed-loop runs and end-to-end commands (under 30 s)
test-fast: $(STAMP)
	$(VPY) -m pytest -q -m "not slow"

# Fuzzed scenario files (tests/scenario/test_fuzz_scenarios.py), FUZZ_EXAMPLES of them
# (the suite runs 40): each loads or is refused in one line naming the file and key
FUZZ_EXAMPLES ?= 10000
fuzz: $(STAMP)
	FUZZ_EXAMPLES=$(FUZZ_EXAMPLES) $(VPY) -m pytest -q tests/scenario/test_fuzz_scenarios.py

# The paper's scenario end to end, everything in out/: the closed loop
# (metrics.json, logs.npz, plots, meshcat.html), the pure S^2 DS (Fig. 4a)
# and the diagram and PBDS tree graphs.
DEMO = diagrams/iiwa_sphere_obstacles.yaml
demo: $(STAMP)
	@echo "DRAKE_PBDS_MODELS_DIR=$(DRAKE_PBDS_MODELS_DIR)"
	$(VENV)/bin/drake-pbds simulate $(DEMO) --out out
	$(VENV)/bin/drake-pbds ds $(DEMO) --out out
	$(VENV)/bin/drake-pbds graph $(DEMO) --out out

# Controller cost per step and its jitter (median, p99, p99.9, max, steps
# over 1 ms per 10k), the loop's, real-time factor, the C++ baseline, Python
# calls per step and obstacle scaling, in one run (figures in
# out/benchmark.json; nothing is asserted).
bench: $(STAMP)
	@mkdir -p out
	$(VENV)/bin/drake-pbds benchmark --json out/benchmark.json

clean:
	rm -rf $(VENV) out build *.egg-info
