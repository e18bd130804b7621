# The README's two commands: `make demo` and `make test`, both from a fresh clone. `make help` lists all.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: help demo test lint typecheck bench clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	# compile the fusion's numba kernels into their cache once, here, not in the logger's first minute
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -c "from fusion.navigator import warm; warm('kf')"
	# and the batch decoders' kernels, over three seconds of the simulated rig's bytes, so that a first
	# convert (or several Dask workers at once) does not compile them
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -c "from firmware_sim.streams import drive; from drivers import \
	registry; d = drive('suburban', duration=3.0); [registry.get(n).batch_decoder(d.devices[n]['baud']) \
	.feed(b''.join(x for _, x in s), 0.0) for n, s in d.streams.items()]"
	# and the capture layer's (MCAP records, message bytes, the dumps' retimer), which the logger uses too
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -c "from tools.capture.writer import warm; warm()"
	touch $(STAMP)

# Each target's `## text` is its line in `make help`, which reads this file and needs nothing installed.
help: ## list the targets
	@awk -F ':.*## ' '/^[a-z][a-z-]*:.*## / { printf "  %-10s %s\n", $$1, $$2 }' $(firstword $(MAKEFILE_LIST))

demo: $(STAMP) ## set up .venv (once) and run `navhil demo`
	$(BIN)/navhil demo

test: $(STAMP) ## the whole test suite
	OPENBLAS_NUM_THREADS=1 $(BIN)/python -m pytest -q

lint: $(STAMP) ## ruff check (rules in pyproject.toml)
	$(BIN)/ruff check .

typecheck: $(STAMP) ## mypy on drivers/ and fusion/ (settings in pyproject.toml)
	$(BIN)/mypy

bench: $(STAMP) ## every benchmark, each against its baseline
	OPENBLAS_NUM_THREADS=1 $(BIN)/python benchmarks/run_all.py

clean: ## remove .venv and the build outputs
	rm -rf $(VENV) build *.egg-info
