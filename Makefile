# The two commands of the README: `make demo` and `make test`. Both set up .venv by themselves.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: install demo fly test bench clean

install: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

demo: install
	$(BIN)/quadstack up --vehicles 9

fly: install
	$(BIN)/quadstack fly pentagon --seed 1 --json var/pentagon.json --plot var/plots

test: install
	$(BIN)/ruff check sim flightstack frames packing quadstack groundstation logs positioning formation tests
	$(BIN)/python -m pytest -n 2 -q

bench: install
	$(BIN)/quadstack bench sim --vehicles 1
	$(BIN)/quadstack bench sim --vehicles 25

clean:
	rm -rf $(VENV) var build *.egg-info
