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

.PHONY: demo test bench stress clean firmware test-firmware firmware-deps browser

$(RUNTIME): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	@# pip's own upgrade pays for itself: pip 23.2 installs ocm's dependencies in 43 s CPU, pip 26 in 28 s
	$(BIN)/python -m pip install --quiet --upgrade pip
	@# first what the actuator model's kernels need (pyproject's lower bounds, pip's latest), then
	@# they compile (python -m ocm.warm --first, from src) while pip installs the rest, mostly waiting.
	@# --no-compile on the first part only: the warm-up byte-compiles what it imports, once, instead
	@# of pip all of scipy before any kernel starts; the rest pip byte-compiles beside the kernels
	@# (without, the demo's three processes each compiled matplotlib's: 40 -> 53 s CPU)
	$(BIN)/python -m pip install --quiet --no-compile numpy scipy numba pydantic
	@# numba's cache does not see a change in a kernel inlined from another module: compile afresh
	find src -path '*/__pycache__/*' \( -name '*.nbi' -o -name '*.nbc' \) -delete
	$(BIN)/python -m pip install --quiet -e . & pip=$$!; \
	  PYTHONPATH=src $(BIN)/python -m ocm.warm --first; warm=$$?; wait $$pip && test $$warm -eq 0
	$(BIN)/python -m ocm.warm --after-first
	touch $(RUNTIME)

$(STAMP): $(RUNTIME)
	@# the test extras install (mostly waiting on the network) while the kernels only the tests use
	@# compile (python -m ocm.warm --after-demo, from src: pip reinstalls the editable ocm meanwhile)
	$(BIN)/python -m pip install --quiet -e '.[test]' & pip=$$!; \
	  PYTHONPATH=src $(BIN)/python -m ocm.warm --after-demo; warm=$$?; wait $$pip && test $$warm -eq 0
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
