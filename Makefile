# Two commands from a fresh clone: `make train` (the default run) and `make test` (lint + tests);
# `make docs` builds the API reference (Sphinx, warnings as errors) into build/docs/html.
# Each creates .venv with the CPU torch wheel and the project when missing, and reuses it after.
# ARGS passes overrides: make train ARGS="train.epochs=2 data.n_scenes=1000"

VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.d2coplan-installed
DOCS_STAMP := $(VENV)/.d2coplan-docs-installed

.PHONY: train test docs install wheel-check robot-check clean-venv

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e ".[test,deploy]"
	touch $(STAMP)

install: $(STAMP)

train: $(STAMP)
	$(PY) -m d2coplan.train $(ARGS)

test: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .
	$(PY) -m pytest $(ARGS)

$(DOCS_STAMP): pyproject.toml $(STAMP)
	$(PY) -m pip install --quiet -e ".[test,deploy,docs]"
	touch $(DOCS_STAMP)

# the API reference from the docstrings; any Sphinx or docstring warning fails the build
docs: $(DOCS_STAMP)
	rm -rf build/docs docs/api/_generated
	$(PY) -m sphinx -W --keep-going -q -b html docs/api build/docs/html
	@echo "docs: build/docs/html/index.html"

# a non-editable install of the built wheel, in a fresh venv, composes the default config
wheel-check: $(STAMP)
	rm -rf build/wheel-venv dist
	$(PY) -m pip wheel --quiet --no-deps --wheel-dir dist .
	python3 -m venv build/wheel-venv
	build/wheel-venv/bin/python -m pip install --quiet torch==2.13.0
	build/wheel-venv/bin/python -m pip install --quiet dist/*.whl
	cd build && wheel-venv/bin/python -m d2coplan.train --cfg job > wheel-config.txt
	grep -q "_target_: d2coplan.nn.CountEncoder" build/wheel-config.txt
	@echo "wheel-check: the installed wheel composes the default config"

# a robot needs no torch: a fresh venv holding only numpy + onnxruntime runs a 20-robot team from
# the programs (and robot.py) that the export writes, on inputs and actions of the batched planner
robot-check: $(STAMP)
	rm -rf build/robot-venv build/robot-team
	$(PY) -m d2coplan.deploy.teamcheck build/robot-team --robots 20
	python3 -m venv build/robot-venv
	build/robot-venv/bin/python -m pip install --quiet numpy "onnxruntime>=1.20"
	build/robot-venv/bin/python -I -c "import importlib.util as u; assert u.find_spec('torch') is None and u.find_spec('d2coplan') is None"
	cd build/robot-team && ../robot-venv/bin/python -I programs/robot.py check programs team.npz

clean-venv:
	rm -rf $(VENV)
