# Two commands do all set-up on a fresh Debian machine with Python 3.11:
#   make demo   plan the embedded House scene (and later: preview, simulated flight)
#   make test   run the whole test suite
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# Every version the project installs, so every machine gets the same set (`make lock` refreshes).
LOCK   := constraints.txt
SYSPKGS := libusb-1.0-0 libgomp1 chromium

.PHONY: demo test test-fast lint sysdeps venv bench lock clean

$(STAMP): pyproject.toml $(LOCK)
	@$(MAKE) --no-print-directory sysdeps
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet -c $(LOCK) pip
	# torch first, pinned: 2.13.0 is the local CPU build; anything else pulls CUDA wheels
	$(PY) -m pip install --quiet -c $(LOCK) torch==2.13.0
	$(PY) -m pip install --quiet -c $(LOCK) -e '.[dev]'
	@touch $(STAMP)

venv: $(STAMP)

sysdeps:
	@missing=""; for p in $(SYSPKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ]; then \
	    echo "installing system packages:$$missing"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null; \
	  else echo "missing system packages:$$missing (run as root: apt-get install$$missing)"; fi; \
	fi

demo: $(STAMP)
	$(VENV)/bin/gcs demo

test: $(STAMP)
	$(PY) -m pytest -q

lint: $(STAMP)
	$(VENV)/bin/ruff check planning simworld gcs tests tools

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(PY) tools/bench_plan.py

# Re-resolve pyproject.toml's ranges from nothing in a scratch venv and write every version.
lock:
	rm -rf build/lock-venv && $(PYTHON) -m venv build/lock-venv
	build/lock-venv/bin/python -m pip install --quiet --upgrade pip
	build/lock-venv/bin/python -m pip install --quiet torch==2.13.0
	build/lock-venv/bin/python -m pip install --quiet -e '.[dev]'
	{ echo "# Written by 'make lock' from pyproject.toml; every machine installs these versions."; \
	  build/lock-venv/bin/python -m pip freeze --exclude-editable --all \
	    | grep -v '^setuptools==\|^wheel==' | sed 's/^torch==\([0-9.]*\)+cpu/torch==\1/'; } > $(LOCK)
	rm -rf build/lock-venv

clean:
	rm -rf $(VENV) build *.egg-info
