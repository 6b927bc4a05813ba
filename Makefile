# Two commands do all set-up on a fresh clone:  `make demo`  and  `make test`.
# tools/system-packages.sh first installs (or names) the Debian packages that pip's build of
# scikit-sparse needs; then .venv is created and the package installed into it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test bench js clean

$(STAMP): pyproject.toml
	PY="$(PY)" sh tools/system-packages.sh
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/modaldef demo

# JavaScript tools of the export tests and the web player's three.js bundle (tools/js, npm ci)
js:
	sh tools/js/setup.sh

test: $(STAMP) js
	$(BIN)/python -m pytest -q tests

bench: $(STAMP) js
	$(BIN)/python benchmarks/bench_runtime.py
	$(BIN)/python benchmarks/bench_scene.py
	$(BIN)/python benchmarks/bench_export.py
	$(BIN)/python benchmarks/physics_figures.py --readme

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info src/modaldef/export/_web/three-bundle.js
