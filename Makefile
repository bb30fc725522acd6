# Tricept kinematics generator.  `make help` lists the targets.
PYTHON   ?= python3
VENV     := .venv
PY       := $(VENV)/bin/python
GEOMETRY ?= derive/geometries/tricept_hp1.toml
OUT      ?= generated

.DEFAULT_GOAL := help
.PHONY: help regenerate check test bench clean venv

help: ## list the targets
	@echo "make regenerate [GEOMETRY=file.toml] [OUT=dir]  derive and write the kernels (default OUT=generated)"
	@echo "make check [GEOMETRY=...] [OUT=...]            paper vs derivation, identities, kernels, freshness"
	@echo "make test                                      the check, then the test suite"
	@echo "make bench                                     time our kernels against CasADi, SymPy (build/bench/results.md)"
	@echo "make venv                                      create .venv from the pinned requirements"
	@echo "make clean                                     remove .venv, build/ and caches"

venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e ".[test]"
	touch $@

regenerate: $(VENV)/.installed
	$(PY) -m derive regenerate --geometry $(GEOMETRY) --out $(OUT)

check: $(VENV)/.installed
	$(PY) -m derive check --geometry $(GEOMETRY) --out $(OUT)

test: $(VENV)/.installed check
	$(PY) -m pytest -q

bench: $(VENV)/.installed
	$(PY) -m derive.bench --geometry $(GEOMETRY) --generated $(OUT)

clean:
	rm -rf $(VENV) build .pytest_cache *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
