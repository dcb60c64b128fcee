# Two entry points: `make demo` (the main job on the bundled samples) and `make test`.
# `make test` runs pytest on every core (pytest-xdist), one test module per worker at a time, so a
# module's fixtures (its servers and browser, a 120 fps build) are made once.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp
DOCS_STAMP := $(VENV)/.docs-stamp

.PHONY: demo test fuzz bench experiments docs timeline-figure clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/mlmg demo --out out

test: $(STAMP)
	$(BIN)/ruff check src tests benchmarks experiments
	$(BIN)/lint-imports
	$(BIN)/python -m pytest -q -n auto --dist loadfile --no-loadscope-reorder

# Bounded fuzzing of the BVH, config, Motion Script and .mlmg readers and the websocket protocol (the tests marked fuzz):
# MLMG_FUZZ inputs per test, with each test's time; `make test` runs them with small budgets.
MLMG_FUZZ ?= 1000
fuzz: $(STAMP)
	MLMG_FUZZ=$(MLMG_FUZZ) $(BIN)/python -m pytest -q -p no:cacheprovider -m fuzz --durations=0 -W ignore::hypothesis.errors.HypothesisWarning

bench: $(STAMP)
	for b in benchmarks/*.py; do $(BIN)/python $$b || exit 1; done

# Every experiment on one build of the sample, its figure and JSON into docs/experiments/, then
# docs/experiments.md from them (experiments/report.py).
EXPERIMENT_GRAPH := out/experiments.mlmg
experiments: $(STAMP)
	mkdir -p out docs/experiments
	$(BIN)/mlmg build examples/bandai.toml -o $(EXPERIMENT_GRAPH) --force
	for e in experiments/*.py; do \
	  case $$e in */common.py|*/report.py) continue;; esac; \
	  $(BIN)/python $$e --graph $(EXPERIMENT_GRAPH) --out docs/experiments || exit 1; \
	done
	$(BIN)/python experiments/report.py

# The timeline of the README and the guide: the demo's run (out/demo.events.json) drawn by `mlmg plot timeline`.
timeline-figure: $(STAMP)
	$(BIN)/mlmg demo --no-serve --out out
	$(BIN)/mlmg plot timeline out/demo.events.json -o docs/img/timeline.png

# The user docs (docs/, mkdocs.yml) into site/; --strict turns a broken link or API reference into a failure.
$(DOCS_STAMP): $(STAMP)
	$(BIN)/python -m pip install -q -e '.[dev,docs]'
	touch $(DOCS_STAMP)

docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict --site-dir site

clean:
	rm -rf $(VENV) out site .pytest_cache
