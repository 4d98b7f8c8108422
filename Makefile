# make sweep          the default sweep: flux laws from both engines, charts, report
# make test           the tests (fast suite; `make test-slow` adds the statistical ones)
# make bench          speed figures, printed and written to bench/bench.json
# make check-install  `pip install .` into a fresh environment outside the tree, then
#                     both engines from a temporary folder
# make lock           write constraints.txt anew (the versions `make setup` installs)
# make docs           publish the default sweep's report and the bench's figure into docs/
PYTHON ?= python3
VENV   ?= .venv
PY      = $(VENV)/bin/python
SWEEP  ?= default
OUT    ?= sweeps/$(notdir $(basename $(SWEEP)))
# every pip call of setup, build environments included, keeps to these versions
CONSTRAINTS = $(CURDIR)/constraints.txt

.PHONY: setup liggghts test test-slow bench sweep docs check-install lock clean

setup: $(VENV)/.installed liggghts

$(VENV)/.installed: pyproject.toml constraints.txt
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	  { echo "Python 3.11 or newer is needed: set PYTHON=/path/to/python3.11"; exit 1; }
	@$(PYTHON) -m venv $(VENV) || { echo "Cannot make a virtual environment: on Debian run 'apt-get install python3-venv'"; exit 1; }
	PIP_CONSTRAINT=$(CONSTRAINTS) $(PY) -m pip install -q --upgrade pip
	PIP_CONSTRAINT=$(CONSTRAINTS) $(PY) -m pip install -q -e '.[test]'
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
	$(PY) -m pycoupling bench --out bench/bench.json

sweep: setup
	$(PY) -m pycoupling sweep $(SWEEP) --out $(OUT)

# The results pages of docs/ are written by the project: after `make sweep` (and
# `make bench` for its figure).
docs: setup
	@test -f sweeps/default/plan.json || { echo "No sweeps/default: run 'make sweep' first"; exit 1; }
	$(PY) -m pycoupling report sweeps/default --publish docs
	@if [ -f bench/cost_by_depth.png ]; then cp bench/cost_by_depth.png docs/figures/bench/; fi

check-install: liggghts
	PYTHON=$(PYTHON) .ci/check-install

# The newest versions that pyproject.toml allows, from a fresh environment outside the tree.
lock:
	@tmp=$$(mktemp -d) && trap 'rm -rf "$$tmp"' EXIT && \
	$(PYTHON) -m venv "$$tmp/venv" && \
	"$$tmp/venv/bin/python" -m pip install -q --upgrade pip && \
	"$$tmp/venv/bin/python" -m pip install -q '.[test]' && \
	{ echo "# The versions that \`make setup\` installs (pip's -c constraints, through PIP_CONSTRAINT),"; \
	  echo "# so that two installs months apart run the same code.  \`make lock\` writes this file"; \
	  echo "# anew from a fresh environment with the newest versions pyproject.toml allows."; \
	  echo "# Written by make lock on $$(date +%Y-%m-%d), Python $$("$$tmp/venv/bin/python" -c 'import platform; print(platform.python_version())')."; \
	  "$$tmp/venv/bin/python" -m pip freeze --all --exclude-editable | grep -v -i -e '^setuptools==' -e '^pycoupling'; \
	} > constraints.txt.tmp && mv constraints.txt.tmp constraints.txt && echo "wrote constraints.txt"

clean:
	rm -rf runs sweeps bench .pytest_cache
