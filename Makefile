# stage6dof — two commands on a fresh machine: `make run` and `make test`.
PY_BOOT ?= python3
APT_INSTALL := DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends
VENV    := .venv
PY      := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
FMU_DIR := build/fmus
FMU_STAMP := $(FMU_DIR)/.built
FMU_SOURCES := $(shell find plant_model controller fmus -type f \( -name '*.py' -o -name '*.toml' -o -name '*.c' -o -name '*.h' \) 2>/dev/null)

.PHONY: run test test-slow fmus bench lint lock clean venv native-tools wine-tools cross-tools tools-note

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

# Debian's mingw-w64 builds the native FMUs' win64 binaries (wine runs them in the slow
# tier); cmake (Debian's) is what fmpy's build of an FMU from its shipped sources runs.
# `make native-tools` installs them when asked (and `make test`, CI's path, asks); `make fmus`
# and `make run` never install anything: without them the win64 binaries are left out and
# the tests that need them skip, naming what is missing (tools-note says so at build time).
native-tools:
	@command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || $(APT_INSTALL) gcc-mingw-w64-x86-64 || \
		echo "note: mingw-w64 could not be installed: native FMUs without win64 binaries"
	@command -v cmake >/dev/null 2>&1 || $(APT_INSTALL) cmake || \
		echo "note: cmake could not be installed: the tests of fmpy's build from the FMUs' sources skip"

wine-tools:
	@command -v wine >/dev/null 2>&1 || $(APT_INSTALL) wine64 wine || \
		echo "note: wine could not be installed: the win64 host tests will skip"

# Debian's aarch64 cross compiler, its C library and qemu-user: the slow tier builds every
# native FMU from its sources/ for aarch64 and runs it under qemu (docs/realtime.md §5).
cross-tools:
	@command -v aarch64-linux-gnu-gcc >/dev/null 2>&1 && test -d /usr/aarch64-linux-gnu/lib && \
		command -v qemu-aarch64 >/dev/null 2>&1 || \
		$(APT_INSTALL) gcc-aarch64-linux-gnu libc6-dev-arm64-cross binutils-aarch64-linux-gnu qemu-user || \
		echo "note: the aarch64 cross tools could not be installed: the aarch64 tests will skip"

tools-note:
	@command -v x86_64-w64-mingw32-gcc >/dev/null 2>&1 || echo "note: no mingw-w64 (x86_64-w64-mingw32-gcc): \
	the native FMUs are built without win64 binaries; make native-tools installs it"
	@command -v cmake >/dev/null 2>&1 || echo "note: no cmake: the tests of fmpy's build from the FMUs' \
	sources will skip; make native-tools installs it"

HARNESS_C := $(wildcard harness/c/*.c harness/c/*.h harness/hil/c/*.c harness/hil/c/*.h)

$(FMU_STAMP): $(STAMP) $(FMU_SOURCES) $(HARNESS_C) | tools-note
	$(PY) -m stage6dof.fmus.build --out $(FMU_DIR)
	$(PY) -m stage6dof.harness.cosim_c
	$(PY) -m stage6dof.harness.hil.runner_build
	touch $(FMU_STAMP)

# make fmus PARAMS=my-stage.toml: every FMU kind from another parameter file, into build/fmus-<sha8>/
# (the default FMUs, which make test uses, stay untouched)
ifdef PARAMS
fmus: $(STAMP) | tools-note
	$(PY) -m stage6dof.fmus.build --params $(PARAMS)
	$(PY) -m stage6dof.harness.cosim_c
else
fmus: $(FMU_STAMP)
endif

run: $(FMU_STAMP)
	$(PY) -m stage6dof.harness reproduce --out results

# CI's path: the native tools first (installed when missing and possible), then the FMUs with them.
test: lint
	$(MAKE) --no-print-directory native-tools
	$(MAKE) --no-print-directory $(FMU_STAMP)
	$(PY) -m pytest -q

test-slow: $(FMU_STAMP) | wine-tools cross-tools
	$(PY) -m pytest -q -m slow

bench: $(FMU_STAMP)
	$(PY) -m bench

lint: $(STAMP)
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

clean:
	rm -rf build results .pytest_cache
