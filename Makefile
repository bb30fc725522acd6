# Tricept kinematics generator.  `make help` lists the targets.
PYTHON   ?= python3
VENV     := .venv
PY       := $(VENV)/bin/python
GEOMETRY ?= derive/geometries/tricept_hp1.toml
# OUT empty: generated/ for the default geometry, build/<file stem>/ for any other (the CLI decides)
OUT      ?=
OUTOPT   := $(if $(OUT),--out $(OUT))

.DEFAULT_GOAL := help
.PHONY: help regenerate figures table1 workspace simulate check lint mypy test test-thorough bench clean venv firmware emulate sanitize fuzz cppcheck consumers linuxcnc machine verify dynamics
FIRMWARE     := $(PY) tools/firmware/firmware.py --geometry $(GEOMETRY) $(OUTOPT)
FUZZ_SECONDS ?= 60

help: ## list the targets
	@echo "make regenerate [GEOMETRY=file.toml] [OUT=dir]  derive and write the kernels; OUT defaults to generated/"
	@echo "                                               for the default geometry and to build/<file stem>/ for any"
	@echo "                                               other (build/robot/ for robot.toml); a folder is written"
	@echo "                                               only when new, empty or made by derive; PHASES=file.json"
	@echo "                                               writes the CPU seconds of each phase of the run"
	@echo "make figures [GEOMETRY=...] [OUT=...]          draw OUT/figures (regenerate draws them too, unless up to date)"
	@echo "make table1 / make workspace                   Table I recomputed; the whole-workspace sweep"
	@echo "make check [GEOMETRY=...] [OUT=...]            paper vs derivation, identities, kernels, freshness"
	@echo "make lint                                      ruff (rules and format) and mypy on the core (make test runs it first)"
	@echo "make test                                      lint and the check, then the test suite (a worker per core and one more, a few minutes)"
	@echo "make test-thorough                             the expensive sweeps: 10,000-point mpmath pass, full fuzz, ..."
	@echo "make bench                                     time our kernels against every rival formulation (CasADi,"
	@echo "                                               SymForce, SymPy), with lower bounds: build/bench/, docs/benchmarks.md"
	@echo "                                               (the whole machine's kernels on the shipped 3-axis wrist too)"
	@echo "make venv                                      create .venv from the pinned requirements"
	@echo "make simulate                                  the CLDK case study (python -m derive simulate --help)"
	@echo "make clean                                     remove .venv, build/ and caches"
	@echo "make firmware [GEOMETRY=...] [OUT=...]         Cortex-M4F (float) and M7 (double) builds of OUT/c: binary check, size and stack table"
	@echo "make emulate [GEOMETRY=...] [OUT=...]          the test vectors on both targets under qemu-system-arm"
	@echo "make sanitize [GEOMETRY=...] [OUT=...]         the C tests under ASan and UBSan"
	@echo "make fuzz [FUZZ_SECONDS=60] [GEOMETRY=...]     libFuzzer over every public function, float and double"
	@echo "make cppcheck [GEOMETRY=...] [OUT=...]         cppcheck at warning level and MISRA C:2012 (fails on a required rule)"
	@echo "make consumers [GEOMETRY=...] [OUT=...]        OUT/c from C++17, and through OUT/c/CMakeLists.txt (host, Cortex-M4F)"
	@echo "make linuxcnc [GEOMETRY=...] [OUT=...]         rewrite OUT/linuxcnc: LinuxCNC kinematics module and simulation config"
	@echo "make verify PROGRAM=f.ngc [GEOMETRY=...] [OUT=...]  run a G-code program in the headless LinuxCNC"
	@echo "                                               simulation: joint ranges, speeds, singularities, stops"
	@echo "make dynamics GEOMETRY=... [OUT=...] [TOOL_PATH=file.csv]  drive sizing with maps into OUT/dynamics (a geometry"
	@echo "                                               with [dynamics]; the case study unless TOOL_PATH)"
	@echo "make machine [CHECK_JSON=DIR]                  the whole machine: both shipped wrist geometries regenerated into"
	@echo "                                               build/<file stem>/ and checked (docs/machine.md); with CHECK_JSON"
	@echo "                                               the check's JSON is written to DIR/<file stem>.json"

venv: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml .ci/constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --disable-pip-version-check pip==26.3
	@# the install must be silent: a warning fails it (a newcomer reads warnings as failure)
	@log=$$($(VENV)/bin/pip install --disable-pip-version-check -c .ci/constraints.txt -e ".[test]" 2>&1) \
	  || { echo "$$log"; exit 1; }; \
	  if echo "$$log" | grep -qi warning; then echo "$$log"; echo "pip install printed a warning"; exit 1; fi
	touch $@

regenerate: $(VENV)/.installed
	$(PY) -m derive regenerate --geometry $(GEOMETRY) $(OUTOPT) $(if $(PHASES),--phases $(PHASES))

figures: $(VENV)/.installed
	$(PY) -m derive figures --geometry $(GEOMETRY) $(OUTOPT)

table1: $(VENV)/.installed
	$(PY) -m derive table1 --geometry $(GEOMETRY) $(OUTOPT)

workspace: $(VENV)/.installed
	$(PY) -m derive workspace --geometry $(GEOMETRY) $(OUTOPT)

check: $(VENV)/.installed
	$(PY) -m derive check --geometry $(GEOMETRY) $(OUTOPT)

# ruff's rules and its formatter (pyproject.toml) over the package, the tests and the tools; mypy
# strict on the core (pyproject.toml [tool.mypy])
lint: $(VENV)/.installed
	$(PY) -m ruff check derive tests tools
	$(PY) -m ruff format --check derive tests tools
	$(MAKE) -s mypy

mypy: $(VENV)/.installed
	$(PY) -m mypy

# pytest workers: one more than the cores this process may use (the compilers and the LinuxCNC
# runs leave a core idle at times; idle workers steal queued tests)
WORKERS  ?= $(shell $(PYTHON) -c "import os; print(len(os.sched_getaffinity(0)) + 1)")

# lint and the check, then the suite; the expensive sweeps are in test-thorough
test: $(VENV)/.installed lint check
	$(PY) -m pytest -q -n $(WORKERS) --dist worksteal --durations=12 -m "not thorough"

test-thorough: $(VENV)/.installed
	$(PY) -m pytest -q -n $(WORKERS) --dist worksteal --durations=12 -m thorough

simulate: $(VENV)/.installed
	$(PY) -m derive simulate --geometry $(GEOMETRY) $(OUTOPT) --law inverse
	$(PY) -m derive simulate --geometry $(GEOMETRY) $(OUTOPT) --law transpose

linuxcnc: $(VENV)/.installed
	$(PY) -m derive linuxcnc --geometry $(GEOMETRY) $(OUTOPT)

verify: $(VENV)/.installed
	@test -n "$(PROGRAM)" || { echo "make verify: give PROGRAM=file.ngc"; exit 2; }
	$(PY) -m derive verify --geometry $(GEOMETRY) $(OUTOPT) $(PROGRAM)

dynamics: $(VENV)/.installed
	$(PY) -m derive dynamics --geometry $(GEOMETRY) $(OUTOPT) --map $(if $(TOOL_PATH),--tool-path $(TOOL_PATH))

MACHINES := tricept_hp1_wrist tricept_hp1_ac_head
machine: $(VENV)/.installed
	@for g in $(MACHINES); do \
	  $(PY) -m derive regenerate --geometry derive/geometries/$$g.toml --out build/$$g && \
	  $(PY) -m derive check --geometry derive/geometries/$$g.toml --out build/$$g \
	    $(if $(CHECK_JSON),--json $(CHECK_JSON)/$$g.json) || exit 1; \
	done

# the default geometry's full run also writes the docs page (docs/benchmarks.md, from docs/benchmarks.json)
bench: $(VENV)/.installed
	$(PY) -m derive.bench --geometry $(GEOMETRY) $(if $(OUT),--generated $(OUT),--docs docs)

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
