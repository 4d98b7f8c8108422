# make sweep   the default sweep: flux laws from both engines, charts, report
# make test    the tests (fast suite; `make test-slow` adds the statistical ones)
# make bench   speed figures, printed and written to bench/bench.json
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
SWEEP  ?= default
OUT    ?= sweeps/$(notdir $(basename $(SWEEP)))

.PHONY: setup liggghts test test-slow bench sweep clean

setup: $(VENV)/.installed liggghts

$(VENV)/.installed: pyproject.toml
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	  { echo "Python 3.11 or newer is needed: set PYTHON=/path/to/python3.11"; exit 1; }
	@$(PYTHON) -m venv $(VENV) || { echo "Cannot make a virtual environment: on Debian run 'apt-get install python3-venv'"; exit 1; }
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	@touch $@

# LIGGGHTS comes from Debian's package; installed through apt when missing and root.
liggghts:
	@if command -v liggghts >/dev/null 2>&1; then :; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "Installing LIGGGHTS (Debian package liggghts, about 100 MB)"; \
	  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends liggghts >/dev/null || \
	  { echo "apt-get could not install liggghts: run 'sudo apt-get install --no-install-recommends liggghts'"; exit 1; }; \
	else \
	  echo "LIGGGHTS is missing: run 'sudo apt-get install --no-install-recommends liggghts'"; exit 1; \
	fi

test: setup
	$(PY) -m pytest -q

test-slow: setup
	$(PY) -m pytest -q -m slow

bench: setup
	$(PY) -m pycoupling.bench --out bench/bench.json

sweep: setup
	$(PY) -m pycoupling.cli sweep $(SWEEP) --out $(OUT)

clean:
	rm -rf runs sweeps bench .pytest_cache
