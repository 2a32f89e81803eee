# Every target sets itself up: a .venv with the project, all its extras and the test tools, and
# the Debian packages the project needs (PortAudio for sounddevice) when we are root with apt.
# `make test` runs `make lint` first (ruff, then the import contracts), then the tests.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
DEB_PACKAGES := libportaudio2

.PHONY: setup test chaos demo bench lint clean system-deps

setup: $(STAMP)

$(STAMP): pyproject.toml
	@$(MAKE) --no-print-directory system-deps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[all,test]'
	@touch $(STAMP)

system-deps:
	@missing=""; for p in $(DEB_PACKAGES); do \
	  dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  echo "installing Debian packages:$$missing"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	else \
	  echo "please install these system packages:$$missing (e.g. sudo apt-get install$$missing)"; \
	fi

test: $(STAMP) lint
	$(PY) -m pytest -q -m "not chaos"

# The fault suite (kills, freezes, floods; a few minutes): tests/chaos/ and the existing tests
# that cover a fault; it ends by writing docs/FAULTS.md from the figures it measured.
chaos: $(STAMP)
	$(PY) -m tests.chaos.report

demo: $(STAMP)
	$(VENV)/bin/aibo demo

bench: $(STAMP)
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/lint-imports --no-cache

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .hypothesis
