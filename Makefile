# The two commands of the README: `make demo` and `make test`. Both create .venv when missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast docs browser lint format bench clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,dask,docs]'
	touch $(STAMP)

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/leadfollow gain paper
	MPLBACKEND=Agg $(BIN)/leadfollow figure paths paper --out out/paper/paths.png
	MPLBACKEND=Agg $(BIN)/leadfollow simulate paper --out out/paper --view
	@echo "figures: out/paper/paths.png (Fig. 1), out/paper/snapshots.png (Fig. 2), out/paper/tracking_error.png (Fig. 3), out/paper/graph.png; interactive replay: out/paper/replay.html"

# The replay's browser test drives Debian's chromium with Playwright (no browser download).
# Installed here when missing and we are root; without it those tests skip with one line.
browser:
	@command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 || \
	  { [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1 && \
	    (apt-get update -qq && apt-get install -y -qq chromium) >/dev/null 2>&1 || \
	    echo "chromium not installed: the browser tests will skip"; }

# The full suite (what CI runs): lint, types, packaging, notebooks and slow tests included.
test: $(STAMP) browser
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n 2 --dist loadgroup --durations=30

# The edit loop: everything but the notebooks and the tests marked slow (> ~5 s each).
test-fast: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n 2 --dist loadgroup -m "not slow and not notebook"

# The documentation site: docs/_build/html/index.html (notebooks executed, cached by jupyter-cache
# in docs/_build/.jupyter_cache). Warnings are errors.
docs: $(STAMP)
	MPLBACKEND=Agg $(BIN)/sphinx-build -W --keep-going -n -b html docs docs/_build/html
	@echo "docs: docs/_build/html/index.html"

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m mypy

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python benchmarks/planner_overhead.py

clean:
	rm -rf $(VENV) out build docs/_build docs/api/generated *.egg-info
