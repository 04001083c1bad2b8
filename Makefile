# Each target sets up .venv itself; run `make test` on a fresh clone.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: demo demo-sim2 test test-slow test-all bench lint clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip

$(STAMP): pyproject.toml | $(PY)
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

# The main job: a generated 10-aircraft scenario flown in-process (one table row per aircraft),
# the separation analysis of its log, its Rerun recording and thesis-style figures.
DEMO := runs/traffic-10
demo: $(STAMP)
	@$(VENV)/bin/fleet scenario new --aircraft 10 --seed 1 --out $(DEMO).toml
	@$(VENV)/bin/fleet run $(DEMO).toml --out $(DEMO)
	@echo
	@$(VENV)/bin/fleet analyze $(DEMO)/run.mcap --json $(DEMO)/analysis.json --plot $(DEMO)/png
	@echo
	@$(VENV)/bin/fleet replay $(DEMO)/run.mcap --rrd $(DEMO)/run.rrd
	@$(VENV)/bin/fleet plot $(DEMO)/run.mcap --out $(DEMO)/png --aircraft AC1
	@echo
	@echo "log (MCAP):      $(DEMO)/run.mcap   (fleet summary / analyze / replay read it)"
	@echo "summary:         $(DEMO)/summary.json, analysis: $(DEMO)/analysis.json"
	@echo "Rerun recording: $(DEMO)/run.rrd     (view: $(VENV)/bin/rerun $(DEMO)/run.rrd)"
	@echo "figures (PNG):   $(DEMO)/png/"

# Thesis Sim 2 (Sec. 5.5.2): the run, its figures and recording, and the truth wind it flew in.
demo-sim2: $(STAMP)
	$(VENV)/bin/fleet run scenarios/thesis-sim2.toml --out runs/thesis-sim2
	$(VENV)/bin/fleet plot runs/thesis-sim2/run.mcap --out runs/thesis-sim2/png
	$(VENV)/bin/fleet replay runs/thesis-sim2/run.mcap --rrd runs/thesis-sim2/run.rrd
	$(VENV)/bin/fleet wind scenarios/thesis-sim2.toml --plot wind.png

# The default test run: everything but the long statistical and Monte Carlo tests (< 15 min).
test: $(STAMP)
	$(PY) -m pytest -n 2 -m "not slow" tests

# The long statistical and Monte Carlo tests (CI runs them after `make test`).
test-slow: $(STAMP)
	$(PY) -m pytest -n 2 -m slow tests

# Both (what .ci/run does).
test-all: test test-slow

bench: $(STAMP)
	$(PY) -m bench

lint: $(STAMP)
	$(PY) -m pip install --quiet ruff
	$(VENV)/bin/ruff check .

clean:
	rm -rf $(VENV) build *.egg-info wind.png runs
