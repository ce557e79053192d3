# Two user-facing targets: `make demo` (the main job) and `make test` (the test suite).
VENV ?= .venv
STAMP := $(VENV)/.installed
SCENARIO ?= scenarios/greenhouse.yaml

.PHONY: demo test

$(STAMP): pyproject.toml scripts/setup.sh
	@VENV=$(VENV) bash scripts/setup.sh

demo: $(STAMP)
	$(VENV)/bin/uncle-exec harvest $(SCENARIO) --out results/demo

# The suite runs on every core (pytest-xdist), then the real-time tests of the Z1 adapter on their own, two at a
# time: the controller double streams state packets at 500 Hz and a core shared with CPU-heavy tests would stall it.
test: $(STAMP)
	$(VENV)/bin/python -m pytest -q -n auto --dist worksteal -m "not realtime"
	$(VENV)/bin/python -m pytest -q -n 2 --dist worksteal -m realtime
