# Two user-facing targets: `make demo` (the main job) and `make test` (the test suite).
VENV ?= .venv
STAMP := $(VENV)/.installed
SCENARIO ?= scenarios/greenhouse.yaml

.PHONY: demo test

$(STAMP): pyproject.toml scripts/setup.sh
	@VENV=$(VENV) bash scripts/setup.sh

demo: $(STAMP)
	$(VENV)/bin/uncle-exec harvest $(SCENARIO) --out results/demo

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q
