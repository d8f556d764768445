# Two commands do all set-up on a fresh machine: `make study` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: study smoke macmpec schemes test test-fast bench lint clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,snopt]'
	touch $(STAMP)

study: $(STAMP)
	$(PY) -m study study default --out results/default
	$(PY) -m study.bench.macmpec_table --out results

smoke: $(STAMP)
	$(PY) -m study study smoke --out results/smoke

macmpec: $(STAMP)
	$(PY) -m study.bench.macmpec_table --out results

schemes: $(STAMP)
	$(PY) -m study.bench.seed_schemes --out results

test: $(STAMP)
	$(PY) -m pytest -q

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow"

bench: $(STAMP)
	$(PY) -m study.bench

lint: $(STAMP)
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) out .pytest_cache
