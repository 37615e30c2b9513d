# mrta: two commands from a fresh clone.
#   make demo   set up .venv, then compare the installed allocators on a generated scenario set
#   make test   set up .venv, then run the lint and type gate and the test suite
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
# torch is installed first, from PyTorch's CPU-only wheel index: from the public index alone the
# same pin resolves to the CUDA build and several GB of nvidia packages. Where that index cannot
# be reached, pip falls back to the default index (and any local wheels pip is configured with),
# which may give the CUDA build. `make setup TORCH_INDEX=` skips the CPU index.
TORCH_VERSION ?= 2.13.0
TORCH_INDEX   ?= https://download.pytorch.org/whl/cpu

.PHONY: setup demo test lint bench clean

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(if $(TORCH_INDEX),$(PIP) install --quiet --timeout 15 --retries 1 --index-url $(TORCH_INDEX) torch==$(TORCH_VERSION) || ,)$(PIP) install --quiet torch==$(TORCH_VERSION)
	$(PIP) install --quiet -e '.[rl,ot,ray,test,lint]'
	touch $@

setup: $(VENV)/.installed

demo: setup
	$(VENV)/bin/mrta benchmark --quick --overwrite --out results/quick

# The gate: ruff (lint and format) and mypy, the same checks as .pre-commit-config.yaml.
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

test: lint
	$(PY) -m pytest -q -n 2 tests

bench: setup
	$(PY) benchmarks/decision_time.py

clean:
	rm -rf $(VENV) results
