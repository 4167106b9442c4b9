# The two quick-start commands (README): `make run` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
BIN     = $(VENV)/bin

.PHONY: setup run test bench clean

# the runtime dependencies at the versions of constraints.txt (numpy and numba are part of
# the engine identity: the service and its workers must have the same)
$(BIN)/.installed: pyproject.toml constraints.txt
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c constraints.txt -e '.[test]'
	touch $@

setup: $(BIN)/.installed

# the main job: the service and its workers on the embedded defaults run the paper's
# sweep (lubrication + breakage); summary table and plots land in wetdem-data/
run: setup
	mkdir -p wetdem-data
	BIN=$(BIN) bash scripts/quickstart.sh

test: setup
	$(BIN)/python -m pytest -q

bench: setup
	$(BIN)/python bench/engine_throughput.py
	$(BIN)/python bench/paper.py
	$(BIN)/python bench/service_load.py
	$(BIN)/python bench/exports.py --frame docs/img/breakage_movie.png

clean:
	rm -rf $(VENV) wetdem-data
