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

# the main job on the embedded defaults
run: setup
	$(BIN)/wetdem pack --count 400 --width-mm 150 --friction 1.482 \
	    --sigma-v-mpa 0.4 -o wetdem-data/specimen.csv

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python bench/engine_throughput.py

clean:
	rm -rf $(VENV) wetdem-data
