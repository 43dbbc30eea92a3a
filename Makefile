# The commands the README gives. Every target uses the project's own virtualenv, .venv/.
VENV := .venv
PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# the CPU build of torch, pinned and installed first: a plain `pip install torch` pulls a multi-GB CUDA build
TORCH := torch==2.13.0

.PHONY: install run test lint benchmark clean

# `make run ARGS=predictor=elman agents=8` hands agents=8 to make, not to the app, which would
# then run without it: refuse any command-line variable that is not one of this file's own
OWN := ARGS VENV PYTHON STAMP TORCH
STRAY := $(filter-out $(OWN),$(foreach v,$(.VARIABLES),$(if $(filter command line,$(origin $(v))),$(v))))
ifneq ($(STRAY),)
$(error $(STRAY): not a make variable; put every override in one quoted ARGS: make run ARGS="predictor=elman agents=8")
endif

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PYTHON) || python3 -m venv $(VENV)
	$(PYTHON) -m pip install '$(TORCH)'
	$(PYTHON) -m pip install -e '.[dev]'
	touch $(STAMP)

run: install  ## the default experiment; pass overrides with ARGS="predictor=elman seed=1"
	$(VENV)/bin/selfdev-run $(ARGS)

test: install  ## the fast suite (slow reproduction runs: ARGS="-m slow")
	$(VENV)/bin/pytest $(ARGS)

lint: install  ## ruff and mypy, as CI runs them
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

benchmark: install
	$(PYTHON) scripts/benchmark.py $(ARGS)

clean:  ## caches and build artefacts; keeps .venv and the runs in outputs/ and multirun/
	find . -path ./$(VENV) -prune -o -name __pycache__ -type d -exec rm -rf {} +
	rm -rf .pytest_cache .ruff_cache .mypy_cache build dist *.egg-info
