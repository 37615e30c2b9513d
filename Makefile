# mrta: two commands from a fresh clone.
#   make demo   set up .venv, then compare the installed allocators on a generated scenario set
#   make test   set up .venv, then run the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip

.PHONY: setup demo test bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	# The CPU build of torch first, so that nothing ever pulls in a multi-GB CUDA build.
	$(PIP) install --quiet torch==2.13.0
	$(PIP) install --quiet -e '.[rl,ot,ray,test]'
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(VENV)/bin/mrta benchmark --quick --out results/quick

test: setup
	$(PY) -m pytest -q -n 2 tests

bench: setup
	$(PY) benchmarks/decision_time.py

clean:
	rm -rf $(VENV) results
