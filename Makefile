# Set-up and everyday commands. `make demo` and `make test` work on a fresh machine
# that has nothing but Python 3.11: both create .venv and install the project first.
PYTHON ?= python3.11
VENV := .venv
STAMP := $(VENV)/.installed

.PHONY: demo test lint benchmark clean browser

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[dev,ray,tflite]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rlocs demo --out demo_out

# The browser tests drive Debian's Chromium through Playwright (Playwright's own browser
# download needs a CDN). Without root or apt the tests that need it skip, saying why.
browser:
	@command -v chromium >/dev/null 2>&1 || (apt-get update -qq && apt-get install -y -qq chromium >/dev/null) \
		|| echo "make: could not install chromium; the browser tests will skip"

# One pytest-xdist worker per core, each with one library thread (tests/conftest.py).
test: $(STAMP) browser
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest -q -rs -n auto --dist loadgroup

# The figures of docs/benchmarks.md (about 30 minutes on 2 cores).
benchmark: $(STAMP)
	$(VENV)/bin/python benchmarks/localization.py --recipes coarse-pooled coarse-dbscan coarse-full default
	$(VENV)/bin/python benchmarks/hard_queries.py
	$(VENV)/bin/python benchmarks/distractors.py --recipes coarse-pooled coarse-dbscan coarse-full default
	$(VENV)/bin/python benchmarks/filter_recall.py

clean:
	rm -rf $(VENV) demo_out .pytest_cache .ruff_cache .hypothesis
