# Set-up and everyday commands. `make demo` and `make test` work on a fresh machine
# that has nothing but Python 3.11: both create .venv and install the project first.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test lint benchmark clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rlocs demo --out demo_out

test: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest -q -rs

# The figures of docs/benchmarks.md (about 30 minutes on 2 cores).
benchmark: $(STAMP)
	$(VENV)/bin/python benchmarks/localization.py --recipes coarse-pooled coarse-dbscan coarse-full default
	$(VENV)/bin/python benchmarks/hard_queries.py
	$(VENV)/bin/python benchmarks/distractors.py --recipes coarse-pooled coarse-dbscan coarse-full default
	$(VENV)/bin/python benchmarks/filter_recall.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache .hypothesis
