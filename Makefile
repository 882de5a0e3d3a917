# Set-up and entry points. Needs only python3 (>= 3.11), pip and make.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: setup main reproduce validate test bench reliability clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,cluster,validate]'
	# The engine loops of the built-in scenarios, compiled now rather than at a first run
	# (README: the figures, and what is left to compile on first use).
	$(BIN)/harness compile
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

# Reliability campaigns (docs/reliability.md): bad inputs, faults, determinism, load; one
# figure per row. ~20 min on the 2-core VM; RELIABILITY_ARGS="--quick" or "--rows mjcf,sigkill".
reliability: $(STAMP)
	$(BIN)/python tests/reliability/reliability_campaigns.py $(RELIABILITY_ARGS)

clean:
	rm -rf $(VENV) build *.egg-info
