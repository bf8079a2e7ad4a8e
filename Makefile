# capdet-mc: two commands set everything up on a fresh machine: `make run`, then `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv run test lint bench clean

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[dev]"
	touch $(STAMP)

venv: $(STAMP)

## The default job (see README): the quick campaign (36 maneuvers, resumable) and its report,
## plus one paper-scenario maneuver written to results/default-solve with its pictures.
run: $(STAMP)
	$(BIN)/capdet-mc run campaigns/quick.yaml
	$(BIN)/capdet-mc report results/quick
	$(BIN)/capdet-mc solve --out results/default-solve --rate-deg-s 3
	$(BIN)/capdet-mc show results/default-solve

test: $(STAMP)
	$(BIN)/ruff check capdet_mc tests
	$(BIN)/pytest -q

lint: $(STAMP)
	$(BIN)/ruff check capdet_mc tests bench

## solve benchmark on one core, single-threaded (the conditions of the speed targets in README)
ONE_CORE := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 RAYON_NUM_THREADS=1 $(shell command -v taskset >/dev/null && echo taskset -c 0)

bench: $(STAMP)
	$(ONE_CORE) $(BIN)/python bench/bench_solve.py
	$(BIN)/python bench/bench_campaign.py

clean:
	rm -rf $(VENV) results
