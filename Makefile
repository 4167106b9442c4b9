# The two quick-start commands (README): `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: setup run test bench clean

$(BIN)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test]'
	touch $@

setup: $(BIN)/.installed

# the main job: the paper's two experiments, results and figures in wetdem-data/
run: setup
	$(BIN)/wetdem run examples/paper_lubrication.toml -o wetdem-data/paper_lubrication.h5
	$(BIN)/wetdem plot wetdem-data/paper_lubrication.h5 --out wetdem-data/paper_lubrication
	$(BIN)/wetdem run examples/paper_breakage.toml -o wetdem-data/paper_breakage.h5
	$(BIN)/wetdem plot wetdem-data/paper_breakage.h5 --out wetdem-data/paper_breakage

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python bench/engine_throughput.py
	$(BIN)/python bench/paper.py

clean:
	rm -rf $(VENV) wetdem-data
