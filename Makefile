# hsttune: every target builds its own virtual environment first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
SPEC   ?= classical

.PHONY: install test analyze tune synth pareto bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test,hinf]'
	touch $(STAMP)

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q

analyze: $(STAMP)
	MPLBACKEND=Agg $(BIN)/hsttune analyze --out results/published

tune: $(STAMP)
	MPLBACKEND=Agg $(BIN)/hsttune tune specs/$(SPEC).toml

pareto: $(STAMP)
	MPLBACKEND=Agg $(BIN)/hsttune pareto specs/$(SPEC).toml

bench: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python bench/run.py

clean:
	rm -rf $(VENV) build *.egg-info

synth: $(STAMP)
	MPLBACKEND=Agg $(BIN)/hsttune synth hinf --out results/hinf-synthesis
