# stage6dof — two commands on a fresh machine: `make run` and `make test`.
PY_BOOT ?= python3
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
FMU_DIR := build/fmus
FMU_STAMP := $(FMU_DIR)/.built
FMU_SOURCES := $(shell find plant_model controller fmus -type f \( -name '*.py' -o -name '*.toml' -o -name '*.c' -o -name '*.h' \) 2>/dev/null)

.PHONY: run test test-slow fmus bench lint lock clean venv

venv: $(STAMP)

# The whole dependency tree comes from the hashed lock file; the project itself is
# installed on top of it, editable, without resolving anything again.
$(STAMP): pyproject.toml requirements.lock
	test -x $(PY) || $(PY_BOOT) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check --require-hashes --no-deps -r requirements.lock
	$(PY) -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
	touch $(STAMP)

# Refresh the lock after changing a dependency in pyproject.toml (needs the venv's uv).
lock: $(STAMP)
	$(VENV)/bin/uv pip compile pyproject.toml requirements-build.in --extra dev --extra sweep \
		--generate-hashes --python-version 3.11 --python-platform x86_64-manylinux_2_28 -o requirements.lock

$(FMU_STAMP): $(STAMP) $(FMU_SOURCES)
	$(PY) -m stage6dof.fmus.build --out $(FMU_DIR)
	touch $(FMU_STAMP)

fmus: $(FMU_STAMP)

run: $(FMU_STAMP)
	$(PY) -m stage6dof.harness reproduce --out results

test: $(FMU_STAMP) lint
	$(PY) -m pytest -q

test-slow: $(FMU_STAMP)
	$(PY) -m pytest -q -m slow

bench: $(FMU_STAMP)
	$(PY) -m bench

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

clean:
	rm -rf build results .pytest_cache
