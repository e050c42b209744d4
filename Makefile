# kaguya-dem: `make demo` (first run on a fresh machine) and `make test`.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
CORES ?= all
SNAKEMAKE := $(BIN)/snakemake

.PHONY: setup demo test test-fast lint dry-run report benchmarks benchmarks-results readme-results test-slurm clean

# The stamp is written only after every install step succeeded, so an interrupted or failed
# install is redone by the next `make`; a change to pyproject.toml reinstalls.
STAMP := $(VENV)/.kaguyadem-installed

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip >/dev/null
	# torch is pinned: 2.13.0 takes the local CPU build; an unpinned torch pulls CUDA (GBs)
	$(BIN)/pip install "torch==2.13.0"
	$(BIN)/pip install -e ".[dev,slurm]"
	touch $(STAMP)

## setup: create .venv and install kaguyadem with its dev and slurm extras
setup: $(STAMP)

## demo: the whole workflow on the bundled synthetic default, then the HTML report
# The console shows a line per finished job, warnings and errors (kaguyadem/console.py);
# the full output, every job's description included, is in .snakemake/log/.
demo: setup
	@set -o pipefail; start=$$(date +%s) && \
	$(SNAKEMAKE) --cores $(CORES) --rerun-incomplete 2>&1 | $(BIN)/python -m kaguyadem.console && \
	mid=$$(date +%s) && \
	$(SNAKEMAKE) --cores 1 --report results/report.html 2>&1 | $(BIN)/python -m kaguyadem.console && \
	end=$$(date +%s) && \
	printf 'Workflow %d min %02d s, HTML report %d s (wall, after the install).\n' \
	  $$(( (mid - start) / 60 )) $$(( (mid - start) % 60 )) $$(( end - mid )) | tee results/demo_time.txt
	@echo
	@echo "Done. Start with results/summary.md and results/report.html"
	@cat results/summary.md

# The suite runs on pytest-xdist workers, one per CPU this process may use (TEST_WORKERS=1:
# one process); tests sharing an expensive fixture stay on one worker (tests/conftest.py).
TEST_WORKERS ?= $(shell $(PYTHON) -c 'import os; print(len(os.sched_getaffinity(0)))' 2>/dev/null || echo 2)
PYTEST_XDIST := -n $(TEST_WORKERS) --dist loadgroup

## test: the whole test suite, the slow end-to-end tests included (creates .venv if missing)
test: setup
	$(BIN)/pytest -q $(PYTEST_XDIST)

## test-fast: the test suite without the tests marked `slow` (those that run Snakemake)
test-fast: setup
	$(BIN)/pytest -q -m "not slow" $(PYTEST_XDIST)

## lint: ruff and snakemake --lint
lint: setup
	$(BIN)/ruff check kaguyadem tests workflow/scripts benchmarks
	$(SNAKEMAKE) --lint

## dry-run: print the DAG's jobs without running them
dry-run: setup
	$(SNAKEMAKE) -n

## benchmarks: print the speed/accuracy tables of benchmarks/
benchmarks: setup
	$(BIN)/python benchmarks/jpeg.py
	$(BIN)/python benchmarks/stereo.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/models.py
	$(BIN)/python benchmarks/synth.py --size 512
	$(BIN)/python benchmarks/dequant.py
	$(BIN)/python benchmarks/residual_ceiling.py
	$(BIN)/python benchmarks/qtable_estimate.py --size 768 --dn 1500 200

## benchmarks-results: score a finished synthetic run (RESULTS=results): against the truth,
## every weighting of the dequant predictors, and the most any correction could cut
RESULTS ?= results
benchmarks-results: setup
	$(BIN)/python benchmarks/against_truth.py --results $(RESULTS)
	$(BIN)/python benchmarks/dequant_weights.py --results $(RESULTS)
	$(BIN)/python benchmarks/bayes_bound.py --results $(RESULTS)

## readme-results: copy the last demo's results/summary.md and timing into docs/results.md and README's demo table
readme-results: setup
	$(BIN)/python benchmarks/readme_results.py

## test-slurm: run config/test.yaml through a local one-node Slurm and compare with a local run
test-slurm: setup
	bash tests/slurm/run.sh

clean:
	rm -rf results logs benchmarks/*/ .snakemake
