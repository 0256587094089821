# crawlerd — every target builds the project's own virtual environment first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test lint bench fuzz clean hil-setup hil systemd-setup systemd-test install

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: venv
	$(BIN)/crawlerd demo --out out/demo --json out/demo/summary.json

test: venv hil-setup systemd-setup
	$(BIN)/ruff check .
	$(BIN)/lint-imports
	$(BIN)/pytest -q -n 2 --dist loadgroup --durations=20  # two workers: tests/conftest.py

lint: venv
	$(BIN)/ruff check .
	$(BIN)/lint-imports

bench: venv
	$(BIN)/python -m tests.bench

# Bad input (issue 5): 1,000,000 random CAN frames and MAVLink messages over the decoders and
# the closed loop under random input; exits 1 on a crash or a setpoint outside limits.
fuzz: venv
	$(BIN)/python -m tests.fuzz --frames 1000000

# HIL: qemu, a stock Debian kernel with vcan (into .hil-cache/) and virtme-ng; idempotent.
hil-setup: venv
	bash tests/hil/setup_vm.sh

# systemd-analyze (Debian: systemd) and systemd-nspawn (systemd-container) for the unit tests.
systemd-setup:
	@command -v systemd-analyze >/dev/null && command -v systemd-nspawn >/dev/null || \
	  { apt-get update -qq && apt-get install -y -qq systemd systemd-container; }

# The shipped unit under a real systemd in a throw-away container (tests/systemd/).
systemd-test: venv systemd-setup
	$(BIN)/python -m tests.systemd.run_container --out out/systemd-test

# On the vehicle, as root: the source and a venv in $(PREFIX), the unit, the can0 .network,
# the crawlerd user, and $(SYSCONFDIR)/crawlerd/crawlerd.yaml unless one is there already.
PREFIX ?= /opt/crawlerd
SYSCONFDIR ?= /etc
INSTALL_PYTHON ?= /usr/bin/python3
CREATE_USER ?= yes
install:
	install -d $(PREFIX) $(SYSCONFDIR)/crawlerd $(SYSCONFDIR)/systemd/system \
	  $(SYSCONFDIR)/systemd/network $(SYSCONFDIR)/sysusers.d
	cp -r pyproject.toml README.md daemon drivers sim config systemd $(PREFIX)/
	$(INSTALL_PYTHON) -m venv $(PREFIX)/.venv
	$(PREFIX)/.venv/bin/pip install --quiet -e $(PREFIX)
	sed -e 's#/opt/crawlerd#$(PREFIX)#g' -e 's#/etc/crawlerd#$(SYSCONFDIR)/crawlerd#g' \
	  systemd/crawlerd.service > $(SYSCONFDIR)/systemd/system/crawlerd.service
	install -m 0644 systemd/80-can0.network $(SYSCONFDIR)/systemd/network/80-can0.network
	install -m 0644 systemd/crawlerd.sysusers $(SYSCONFDIR)/sysusers.d/crawlerd.conf
	test -e $(SYSCONFDIR)/crawlerd/crawlerd.yaml || \
	  install -m 0644 config/vehicle.example.yaml $(SYSCONFDIR)/crawlerd/crawlerd.yaml
	test -e $(SYSCONFDIR)/crawlerd/scenarios || cp -r config/scenarios $(SYSCONFDIR)/crawlerd/
	if [ "$(CREATE_USER)" = yes ]; then systemd-sysusers $(SYSCONFDIR)/sysusers.d/crawlerd.conf; fi
	if [ -d /run/systemd/system ]; then systemctl daemon-reload; fi
	$(PREFIX)/.venv/bin/crawlerd check-config $(SYSCONFDIR)/crawlerd/crawlerd.yaml >/dev/null

# HIL run: crawlerd run and crawlerd sim as processes on vcan0 (in a VM where the host has no
# CAN): tracking, then kill -9 (tests/hil/hil_scenario.py). Last line: the summary as JSON.
hil: hil-setup
	@status=0; $(BIN)/python tests/hil/run_in_vm.py --outdir out/hil --timeout 900 -- \
		$(BIN)/python tests/hil/hil_scenario.py --out out/hil || status=$$?; \
		tail -n1 out/hil/stdout.log; exit $$status

clean:
	rm -rf $(VENV) out bench-results.json

# Each fault injected into a running demo: fault-matrix.json / .md at the repo root (~2 min).
.PHONY: faults soak
faults: venv
	$(BIN)/python -m tests.fault_suite --out-dir . --with-kill

# 30 minutes at 1 kHz with random faults: memory growth, deadline misses over time.
soak: venv
	$(BIN)/python -m tests.soak --minutes 30 --interval-s 60 --out out/soak/soak.json
