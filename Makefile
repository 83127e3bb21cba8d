# Each target works on a fresh machine with only Python 3.10+ and pip.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast bench clean

$(BIN)/python:
	@echo "== creating the virtual environment $(VENV)"
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	@echo "== installing windback and its dependencies into $(VENV) (once; about a minute, quiet while it works)"
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)
	@echo "== installed: $(BIN)/gcs and $(BIN)/sitl"

demo: $(STAMP)
	@echo "== flying missions/jet_roundtrip.yaml against the simulated vehicle, in real time (about 45 s; Ctrl-C lands)"
	$(BIN)/gcs fly missions/jet_roundtrip.yaml --sitl

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-fast: $(STAMP)
	$(BIN)/python -m pytest -q -m "not sitl"

bench: $(STAMP)
	@for b in bench/*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info
