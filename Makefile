# Two entry points that set themselves up on a fresh machine:
#   make demo   the paper's pipeline on the built-in Table 1 design -> out/
#   make test   the test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test bench clean firmware test-firmware firmware-deps

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/ocm demo --out out

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest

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
	rm -rf $(VENV) out .pytest_cache firmware/build
