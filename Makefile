# stage6dof — two commands on a fresh machine: `make run` and `make test`.
PY_BOOT ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
FMU_DIR := build/fmus
FMU_STAMP := $(FMU_DIR)/.built
FMU_SOURCES := $(shell find plant_model controller fmus -type f \( -name '*.py' -o -name '*.toml' -o -name '*.c' -o -name '*.h' \) 2>/dev/null)

.PHONY: run test test-slow fmus bench lint clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PY_BOOT) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev,sweep]'
	touch $(STAMP)

$(FMU_STAMP): $(STAMP) $(FMU_SOURCES)
	$(PY) -m fmus.build --out $(FMU_DIR)
	touch $(FMU_STAMP)

fmus: $(FMU_STAMP)

run: $(FMU_STAMP)
	$(PY) -m harness reproduce --out results

test: $(FMU_STAMP)
	$(PY) -m ruff check .
	$(PY) -m pytest -q

test-slow: $(FMU_STAMP)
	$(PY) -m pytest -q -m slow

bench: $(FMU_STAMP)
	$(PY) -m bench

lint: $(STAMP)
	$(PY) -m ruff check .

clean:
	rm -rf build results .pytest_cache
