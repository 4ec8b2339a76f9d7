# PSE Variation — developer entry points.
#   make test    set up .venv (Python 3.11, pinned bpy/numpy/scipy) and run every test
#   make demo    set up .venv and run the main study on the built-in demo part into out/demo/
#   make bench   run the benchmarks in bench/ (results as JSON in bench/results/)
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: test demo bench venv clean

venv: $(STAMP)

$(STAMP): requirements.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is required (bpy wheels are cp311 only): set PYTHON=/path/to/python3.11"'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	@touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

demo: $(STAMP)
	$(PY) pse_addon/cli.py run presets/hinge_plate_six_sigma.toml --out out/demo

bench: $(STAMP)
	$(PY) bench/run_all.py

clean:
	rm -rf out bench/results .pytest_cache
