# crawlerd — every target builds the project's own virtual environment first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test lint bench clean hil-setup

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: venv
	$(BIN)/crawlerd demo --out out/demo --json out/demo/summary.json

test: venv hil-setup
	$(BIN)/ruff check .
	$(BIN)/pytest -q

lint: venv
	$(BIN)/ruff check .

bench: venv
	$(BIN)/python -m tests.bench

# HIL: qemu, a stock Debian kernel with vcan (into .hil-cache/) and virtme-ng; idempotent.
hil-setup: venv
	bash tests/hil/setup_vm.sh

clean:
	rm -rf $(VENV) out bench-results.json
