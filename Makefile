# Finds a Python >= 3.12 (drake 1.58 needs it): $(PYTHON) if given, else the
# first of python3.13, python3.12, python3 on PATH, else a pyenv install.
VENV ?= .venv
PY_OK = import sys; sys.exit(0 if sys.version_info >= (3, 12) else 1)
ifeq ($(origin PYTHON),undefined)
PYTHON := $(shell for p in python3.13 python3.12 python3 \
	$$(pyenv root 2>/dev/null)/versions/3.1[2-9]*/bin/python3; do \
	  command -v $$p >/dev/null 2>&1 && PYENV_VERSION= $$p -c '$(PY_OK)' 2>/dev/null && { echo $$p; break; }; \
	done)
endif
VPY = $(VENV)/bin/python
STAMP = $(VENV)/.installed

.PHONY: test venv demo bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	@test -n "$(PYTHON)" || { echo "error: no Python >= 3.12 found; set PYTHON=/path/to/python3.12" >&2; exit 1; }
	@test -x $(VPY) || $(PYTHON) -m venv $(VENV)
	$(VPY) -m pip install -q --upgrade pip
	$(VPY) -m pip install -q -e '.[test]'
	@touch $@

test: $(STAMP)
	$(VPY) -m pytest -q

clean:
	rm -rf $(VENV) out build *.egg-info
