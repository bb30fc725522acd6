# Tricept kinematics generator.  `make help` lists the targets.
PYTHON   ?= python3
VENV     := .venv
PY       := $(VENV)/bin/python
GEOMETRY ?= derive/geometries/tricept_hp1.toml
OUT      ?= generated

.DEFAULT_GOAL := help
.PHONY: help regenerate figures table1 workspace simulate check test bench clean venv firmware emulate sanitize fuzz cppcheck consumers
FIRMWARE     := $(PY) tests/firmware/firmware.py --geometry $(GEOMETRY) --out $(OUT)
FUZZ_SECONDS ?= 60

help: ## list the targets
	@echo "make regenerate [GEOMETRY=file.toml] [OUT=dir]  derive and write the kernels (default OUT=generated)"
	@echo "make figures [GEOMETRY=...] [OUT=...]          draw OUT/figures (regenerate also redraws them)"
	@echo "make table1 / make workspace                   Table I recomputed; the whole-workspace sweep"
	@echo "make check [GEOMETRY=...] [OUT=...]            paper vs derivation, identities, kernels, freshness"
	@echo "make test                                      the check, then the test suite"
	@echo "make bench                                     time our kernels against CasADi, SymPy (build/bench/results.md)"
	@echo "make venv                                      create .venv from the pinned requirements"
	@echo "make simulate                                  the CLDK case study (python -m derive simulate --help)"
	@echo "make clean                                     remove .venv, build/ and caches"
	@echo "make firmware [GEOMETRY=...] [OUT=...]         Cortex-M4F (float) and M7 (double) builds of OUT/c: binary check, size and stack table"
	@echo "make emulate [GEOMETRY=...] [OUT=...]          the test vectors on both targets under qemu-system-arm"
	@echo "make sanitize [GEOMETRY=...] [OUT=...]         the C tests under ASan and UBSan"
	@echo "make fuzz [FUZZ_SECONDS=60] [GEOMETRY=...]     libFuzzer over every public function, float and double"
	@echo "make cppcheck [GEOMETRY=...] [OUT=...]         cppcheck at warning level and MISRA C:2012 (fails on a required rule)"
	@echo "make consumers [GEOMETRY=...] [OUT=...]        OUT/c from C++17, and through OUT/c/CMakeLists.txt (host, Cortex-M4F)"

venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml .ci/constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet pip==26.3
	$(VENV)/bin/pip install --quiet -c .ci/constraints.txt -e ".[test]"
	touch $@

regenerate: $(VENV)/.installed
	$(PY) -m derive regenerate --geometry $(GEOMETRY) --out $(OUT)

figures: $(VENV)/.installed
	$(PY) -m derive figures --geometry $(GEOMETRY) --out $(OUT)

table1: $(VENV)/.installed
	$(PY) -m derive table1 --geometry $(GEOMETRY) --out $(OUT)

workspace: $(VENV)/.installed
	$(PY) -m derive workspace --geometry $(GEOMETRY) --out $(OUT)

check: $(VENV)/.installed
	$(PY) -m derive check --geometry $(GEOMETRY) --out $(OUT)

test: $(VENV)/.installed check
	$(PY) -m pytest -q

simulate: $(VENV)/.installed
	$(PY) -m derive simulate --geometry $(GEOMETRY) --out $(OUT) --law inverse
	$(PY) -m derive simulate --geometry $(GEOMETRY) --out $(OUT) --law transpose

bench: $(VENV)/.installed
	$(PY) -m derive.bench --geometry $(GEOMETRY) --generated $(OUT)

firmware emulate sanitize: $(VENV)/.installed
	$(FIRMWARE) $(subst firmware,build,$@)

cppcheck: $(VENV)/.installed
	$(FIRMWARE) cppcheck

consumers: $(VENV)/.installed
	$(FIRMWARE) cxx
	$(FIRMWARE) cmake

fuzz: $(VENV)/.installed
	$(FIRMWARE) fuzz --seconds $(FUZZ_SECONDS)

clean:
	rm -rf $(VENV) build .pytest_cache *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
