# PSE Variation — developer entry points.
#   make test       set up .venv (Blender 5.0), .venv42 (Blender 4.2 LTS) and .venv45 (Blender 4.5 LTS),
#                   build the extension zips, lint (ruff), run every test on 5.0 and, on 4.2 and 4.5,
#                   the tests of what can differ between Blender versions (LTS_TESTS)
#   make demo       set up .venv and run the main study on the built-in demo part into out/demo/
#   make extension  download the scipy wheels and build the per-platform zips into dist/
#   make native     compile the kernels in core/native/ (the Monte Carlo's tiles, W, the mesh checks,
#                   the sampler) for every platform
#   make bench      run the benchmarks in bench/ (results as JSON in bench/results/)
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
VENV42 := .venv42
PY42   := $(VENV42)/bin/python
STAMP42 := $(VENV42)/.installed
VENV45 := .venv45
PY45   := $(VENV45)/bin/python
STAMP45 := $(VENV45)/.installed
PIP_FLAGS := --quiet --disable-pip-version-check

.PHONY: test lint demo docs bench extension native venv clean ccx

venv: $(STAMP)

$(STAMP): requirements.txt
	@$(PYTHON) -c 'import sys; assert sys.version_info[:2] == (3, 11), "Python 3.11 is required (bpy wheels are cp311 only): set PYTHON=/path/to/python3.11"'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install $(PIP_FLAGS) -r requirements.txt
	@touch $(STAMP)

$(STAMP42): requirements-blender42.txt
	$(PYTHON) -m venv $(VENV42)
	$(PY42) -m pip install $(PIP_FLAGS) -r requirements-blender42.txt
	@touch $(STAMP42)

$(STAMP45): requirements-blender45.txt
	$(PYTHON) -m venv $(VENV45)
	$(PY45) -m pip install $(PIP_FLAGS) -r requirements-blender45.txt
	@touch $(STAMP45)

native: $(STAMP)
	$(PY) tools/build_native.py

extension: $(STAMP) native
	$(PY) tools/build_extension.py

# CalculiX (ccx) for the restrained (compliant) analysis: installed where missing and the machine allows.
ccx:
	@command -v ccx >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing CalculiX (apt-get install calculix-ccx)"; \
	    (apt-get install -y -qq calculix-ccx >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq calculix-ccx)) ; \
	  else \
	    echo "CalculiX (ccx) is missing: install it (Debian/Ubuntu: sudo apt-get install calculix-ccx; FreeCAD ships it on Windows/macOS) or set PSE_CCX"; \
	  fi; }

# What can differ between Blender versions, run on the LTS releases too: installing the built zip,
# registering, the operators' API, drawing every panel, the preferences, what the scene writes
# (keys, actions, Geometry Nodes, legends, saving), Edit Control Net, and a study written by the
# command line and re-read in a plain Blender of that version. The engine and the command line's
# own flows run once, on 5.0.
LTS_TESTS := tests/addon/test_install.py tests/addon/operators tests/addon/panels tests/addon/properties \
             tests/addon/scene tests/addon/edit tests/addon/jobs/test_lossless.py
# Two workers: the tests are independent (each has its own scene, user folder and temp folders).
PYTEST := -m pytest -n 2 --durations=15

lint: $(STAMP)
	$(PY) -m ruff check .

test: $(STAMP) $(STAMP42) $(STAMP45) native extension ccx lint
	$(PY) $(PYTEST)
	$(PY42) $(PYTEST) $(LTS_TESTS) -m "not main_blender_only"
	$(PY45) $(PYTEST) $(LTS_TESTS) -m "not main_blender_only"

demo: $(STAMP) native ccx
	$(PY) pse_addon/cli.py run presets/hinge_plate_six_sigma.toml --out out/demo --overwrite

docs: $(STAMP) native ccx
	$(PY) tools/make_docs.py

bench: $(STAMP) native
	$(PY) bench/run_all.py

clean:
	rm -rf out dist bench/results .pytest_cache core/native/lib
