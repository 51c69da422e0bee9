# EV3 SLAM. `make run` sets everything up and serves the dashboard; `make test` runs every check.
# Set-up steps are file targets, so a second run with nothing changed does almost nothing.

PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
HOST ?= 127.0.0.1
PORT ?= 8000
DATA_DIR ?= data
FRONTEND_SOURCES := $(shell find frontend/src frontend/index.html frontend/build.mjs -type f 2>/dev/null)
# What `npm run build` makes: the dashboard, and Swagger UI's files for /docs (no CDN).
FRONTEND_BUILT := frontend/dist/index.html frontend/dist/docs-assets/swagger-ui-bundle.js

.PHONY: setup run test lint typecheck pytest frontend-check bench lock clean

setup: $(VENV)/.apt-installed $(VENV)/.installed $(FRONTEND_BUILT)

run: setup
	$(PY) -m backend serve --host $(HOST) --port $(PORT) --data-dir $(DATA_DIR)

test: setup lint typecheck frontend-check pytest

lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

typecheck: $(VENV)/.installed
	$(VENV)/bin/mypy

frontend-check: frontend/node_modules/.installed
	cd frontend && npm run --silent check && npm test --silent

pytest: setup
	$(VENV)/bin/pytest

bench: setup
	$(PY) -m backend bench --out BENCHMARKS.md

# Regenerate the lock files from pyproject.toml's pins (run after changing a dependency):
# requirements.lock for serving (the Dockerfile), requirements-dev.lock for everything.
lock:
	rm -rf /tmp/ev3slam-lock && $(PYTHON) -m venv /tmp/ev3slam-lock
	/tmp/ev3slam-lock/bin/pip install --quiet .
	/tmp/ev3slam-lock/bin/pip freeze --exclude ev3slam > requirements.lock
	/tmp/ev3slam-lock/bin/pip install --quiet '.[dev]'
	/tmp/ev3slam-lock/bin/pip freeze --exclude ev3slam > requirements-dev.lock

clean:
	rm -rf $(VENV) frontend/node_modules frontend/dist test-output

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)

$(VENV)/.installed: pyproject.toml requirements-dev.lock | $(VENV)/bin/python
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements-dev.lock
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -e .
	touch $@

$(VENV)/.apt-installed: apt-packages.txt scripts/install-apt-packages.sh | $(VENV)/bin/python
	scripts/install-apt-packages.sh apt-packages.txt
	touch $@

frontend/node_modules/.installed: frontend/package.json frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund --loglevel=error
	touch $@

$(FRONTEND_BUILT) &: frontend/node_modules/.installed $(FRONTEND_SOURCES)
	cd frontend && npm run --silent build
	touch $(FRONTEND_BUILT)
