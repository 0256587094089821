# crawlerd — every target builds the project's own virtual environment first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test lint bench clean hil-setup hil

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

# HIL run: crawlerd run and crawlerd sim as processes on vcan0 (in a VM where the host has no
# CAN): tracking, then kill -9 (tests/hil/hil_scenario.py). Last line: the summary as JSON.
hil: hil-setup
	@status=0; $(BIN)/python tests/hil/run_in_vm.py --outdir out/hil --timeout 420 -- \
		$(BIN)/python tests/hil/hil_scenario.py --out out/hil || status=$$?; \
		tail -n1 out/hil/stdout.log; exit $$status

clean:
	rm -rf $(VENV) out bench-results.json
