# Two entry points that set themselves up on a fresh machine:
#   make demo   the paper's pipeline (Table 1 actuator, calibrated paper_fit robot) -> out/
#   make test   ruff, mypy, then the test suite on every core (pytest-xdist)
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
# two install stamps: RUNTIME (ocm and its dependencies, the kernels and tables `ocm demo` uses)
# for make demo; STAMP (RUNTIME, the test extras, every kernel) for make test and the others
RUNTIME := $(VENV)/.runtime
STAMP  := $(VENV)/.installed
# The kernels RUNTIME's warm-up compiles (python -m ocm.warm): the demo's for make demo, every one
# for the targets that need STAMP (one warm-up: the demo's and then the rest's took 8-13 s longer on
# 2 CPUs, the second's processes loading again what the first's had compiled). RUNTIME records it.
WARM := --demo
$(STAMP): WARM :=

.PHONY: demo test bench stress clean firmware test-firmware firmware-deps browser

# The installer: uv (from PyPI, put into the venv by pip: ocm's dependencies in about 4 s CPU where
# pip takes 25), or, where uv cannot be had, the venv's own pip. Neither byte-compiles what it
# installs: each module is compiled once, at its first import (below), only what is imported.
INSTALL = sh -c 'if test -x $(BIN)/uv; then exec $(BIN)/uv pip install --quiet --python $(BIN)/python "$$@"; \
  else exec $(BIN)/python -m pip install --quiet --no-compile "$$@"; fi' install
# Python's default, whatever the caller's shell says: the first import of a module writes its
# bytecode. With PYTHONDONTWRITEBYTECODE set, every process of the warm-up, the demo and the suite
# compiled numpy's, scipy's and numba's sources again (about 4 s CPU each).
unexport PYTHONDONTWRITEBYTECODE

$(RUNTIME): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv --without-pip $(VENV)
	@# uv: by this Python's pip into the venv (no pip of the venv's own: 6 s CPU); failing that by
	@# the venv's pip; failing that the venv's pip installs everything (upgraded: pip 23.2 takes
	@# 43 s CPU for ocm's dependencies, pip 26 28 s)
	test -x $(BIN)/uv || $(PYTHON) -m pip install -qq --prefix $(VENV) uv >/dev/null 2>&1 || true
	test -x $(BIN)/uv || $(BIN)/python -m pip --version >/dev/null 2>&1 || $(BIN)/python -m ensurepip --default-pip >/dev/null
	test -x $(BIN)/uv || $(BIN)/python -m pip install --quiet uv || $(BIN)/python -m pip install --quiet --upgrade pip
	$(INSTALL) -e .
	@# numba's cache does not see a change in a kernel inlined from another module: compile afresh
	find src -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
	@# the lanes in one process per CPU (the actuator model's kernels, then the tables, here; the
	@# others on coarse tables that need no compiled kernel)
	$(BIN)/python -m ocm.warm $(WARM)
	echo "$(or $(WARM),every kernel)" > $(RUNTIME)

$(STAMP): $(RUNTIME)
	$(INSTALL) -e '.[test]'
	@# after make demo's install (or one older than this record): the kernels only the tests use
	grep -qx 'every kernel' $(RUNTIME) || $(BIN)/python -m ocm.warm --after-demo
	touch $(STAMP)

demo: $(RUNTIME)
	MPLBACKEND=Agg $(BIN)/ocm demo --out out

# Debian's chromium for the viewer's browser tests (tests/test_viewer_browser.py), as root through
# apt-get when missing; playwright drives it (it never downloads a browser of its own).
browser:
	@test -x /usr/bin/chromium || { echo "installing chromium"; apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; }

test: $(STAMP) browser
	$(BIN)/ruff check src tests benchmarks firmware
	@# the type check runs beside the suite (its CPU fits in the suite's idle moments); both must pass
	$(BIN)/mypy > $(VENV)/mypy.log 2>&1 & mypy=$$!; \
	  MPLBACKEND=Agg $(BIN)/python -m pytest -n auto; tests=$$?; \
	  wait $$mypy; typed=$$?; echo "mypy:"; cat $(VENV)/mypy.log; test $$tests -eq 0 && test $$typed -eq 0

# The suite (on every core, as make test) RUNS times beside two CPU-bound processes (a loaded shared machine);
# SELECT narrows it, e.g. make stress RUNS=10 SELECT='-k "serial or emulat or twin"'.
# Logs: out/stress/run_<n>.log.
RUNS   ?= 5
SELECT ?=
stress: $(STAMP)
	@mkdir -p out/stress; python3 -c 'while True: pass' & h1=$$!; python3 -c 'while True: pass' & h2=$$!; \
	trap "kill $$h1 $$h2" EXIT; trap "exit 130" INT TERM; ok=0; \
	for i in $$(seq $(RUNS)); do \
	  t0=$$(date +%s); log=out/stress/run_$$i.log; \
	  if MPLBACKEND=Agg $(BIN)/python -m pytest -n auto $(SELECT) >$$log 2>&1; then ok=$$((ok + 1)); r=passed; else r=FAILED; fi; \
	  echo "run $$i: $$r in $$(( $$(date +%s) - t0 )) s: $$(tail -n 1 $$log)"; \
	done; echo "stress: $$ok of $(RUNS) runs passed"; test $$ok -eq $(RUNS)

bench: $(STAMP)
	for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

# The real board firmware (firmware/README.md): Debian's AVR toolchain and simavr,
# installed as root through apt-get when missing.
FIRMWARE_DEBS := gcc-avr avr-libc binutils-avr arduino-core-avr simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config gcc make

firmware-deps:
	@missing=$$(for p in $(FIRMWARE_DEBS); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing; \
	fi

# The sketch for an Arduino Uno and the simavr harness -> firmware/build/
firmware: firmware-deps
	$(MAKE) -C firmware

# The firmware's own tests (tests/test_firmware*.py, marker `firmware`; plain
# `make test` deselects them) against the binary in simavr.
test-firmware: firmware $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -m firmware tests/test_firmware*.py

clean:
	rm -rf $(VENV) out .pytest_cache .mypy_cache firmware/build
