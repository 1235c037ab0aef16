# valverig: every target sets itself up (.venv, dependencies), so a fresh clone needs only
# `make run` or `make test`.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# the frontend's npm packages (uPlot), from its committed lock file; rerun when it changes
FRONTEND_STAMP := frontend/node_modules/.installed

.PHONY: install run test lint docs bench clean

install: $(STAMP) $(FRONTEND_STAMP)

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)

$(FRONTEND_STAMP): frontend/package-lock.json
	cd frontend && npm ci --no-audit --no-fund --loglevel=error
	@touch $(FRONTEND_STAMP)

run: install
	$(BIN)/valverig serve --host 127.0.0.1 --port 8000

lint: install
	$(BIN)/ruff check backend tests bench

# the manual (mkdocs.yml, docs/); --strict: a broken link or a page missing from the nav fails
docs: install
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

# the suite in parallel (pytest-xdist): many tests wait on processes, sockets and browsers,
# so three workers keep this 2-core machine busy; PYTEST_WORKERS=0 runs it in one process
PYTEST_WORKERS ?= 3
# pytest exits 5 when it collects nothing; that is a failure of the suite, not a pass.
test: install
	$(BIN)/ruff check backend tests bench
	$(MAKE) --no-print-directory docs
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadgroup $(PYTEST_ARGS)

bench: install
	$(BIN)/python bench/run_all.py

clean:
	find backend -name "*.nbi" -delete -o -name "*.nbc" -delete
	rm -rf $(VENV) .pytest_cache .ruff_cache frontend/node_modules site
