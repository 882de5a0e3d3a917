# Set-up and entry points. Needs only python3 (>= 3.11), pip and make.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup main reproduce validate test bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

# The main job (README, first section): the paper reproduction, report in logs/reproduce/.
main: reproduce

reproduce: $(STAMP)
	$(BIN)/harness reproduce --out logs/reproduce

validate: $(STAMP)
	$(BIN)/harness validate

# The whole test suite (README, first section; .ci/run calls this target).
test: $(STAMP)
	$(BIN)/python -m pytest -q

# Benchmarks: each prints the ratio it targets and the two measurements behind it.
bench: $(STAMP)
	$(BIN)/python bench/crosscheck_bench.py
	$(BIN)/python bench/engine_bench.py
	$(BIN)/python bench/logging_bench.py
	$(BIN)/python bench/log_bench.py

clean:
	rm -rf $(VENV) build *.egg-info
