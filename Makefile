# Two commands set everything up on a fresh clone: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo test test-fast test-slow lint bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned exactly: this CPU wheel lies on the machine's disk (any other spec downloads GBs)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/gato demo $(DEMO_ARGS)

test: $(STAMP)
	$(BIN)/pytest

test-fast: $(STAMP)
	$(BIN)/pytest -m "not slow and not e2e"

test-slow: $(STAMP)
	$(BIN)/pytest -m slow

lint: $(STAMP)
	$(BIN)/ruff check src tests bench scripts
	$(BIN)/ruff format --check src tests bench scripts

bench: $(STAMP)
	@# every bench/*.py except the shared helpers (_*.py); a failing one (e.g. missing demo/ or data/all) does not
	@# stop the others, and make bench fails at the end naming it
	@failed=""; for b in $$(ls bench/*.py | grep -v '/_'); do echo "== $$b"; $(BIN)/python $$b || failed="$$failed $$b"; \
	done; if [ -n "$$failed" ]; then echo "make bench: these failed:$$failed"; exit 1; fi

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
