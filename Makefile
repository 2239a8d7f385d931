# The two commands of the README. Both set up .venv when it is missing or out of date.
VENV    := .venv
STAMP   := $(VENV)/.installed
JOBS    ?= 2

.PHONY: report test test-all lint setup lock clean

report: $(STAMP)
	$(VENV)/bin/snakemake -j$(JOBS) results/report.html

# The fast tier: every unit and small-workflow test (minutes; run it before every commit).
test: $(STAMP)
	$(VENV)/bin/python -m pytest -m "not slow"

# Everything: the fast tier plus the whole-workflow, DVC and demo runs (what CI runs).
test-all: $(STAMP)
	$(VENV)/bin/python -m pytest

# Style and workflow checks (CI runs them too).
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/snakefmt --check Snakefile workflow/
	$(VENV)/bin/snakemake --lint

setup: $(STAMP)

$(STAMP): requirements.lock pyproject.toml tools/bootstrap.sh
	bash tools/bootstrap.sh

# Re-resolve the pins from pyproject.toml (needs the package registry).
lock:
	rm -rf build/lockenv && python3.11 -m venv build/lockenv
	build/lockenv/bin/pip install -q torch==2.13.0 ".[dev]"
	{ head -n 2 requirements.lock; build/lockenv/bin/pip freeze --exclude marinesnow; } > requirements.lock.tmp
	mv requirements.lock.tmp requirements.lock

clean:
	rm -rf results .snakemake
