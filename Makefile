# gimbal-gym developer entry points. Needs Rust (cargo) and Python 3.11 (python3 -m venv).
#
#   make demo   set up .venv, build the release extension, run python -m gimbal_gym.demo
#   make test   set up, then Rust fmt/clippy/tests, ruff, the stub check and pytest
#   make dev    set up and (re)build the extension only
#   make clean  remove .venv, the built extension and cargo's target/
#
# Set-up is incremental: .venv is created once and reused, packages are reinstalled only
# when requirements-dev.txt changes, the extension is rebuilt only when Rust sources,
# manifests or pyproject.toml change.

SHELL := bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := test

VENV ?= .venv
PYTHON := $(VENV)/bin/python
PACKAGES := $(VENV)/.installed-requirements
EXTENSION := $(VENV)/.built-extension
RUST_INPUTS := Cargo.toml Cargo.lock pyproject.toml \
	$(shell find crates -name '*.rs' -o -name Cargo.toml)
PY_DIRS := $(wildcard python tests benchmarks)

# cargo and maturin must see the same PyO3 configuration, or each would invalidate the
# other's build of pyo3 (its build script reruns when these change).
PYO3_ENV = PYO3_PYTHON="$(abspath $(PYTHON))" PYO3_BUILD_EXTENSION_MODULE=1 \
	PYO3_ENVIRONMENT_SIGNATURE="$$("$(PYTHON)" -c 'import struct, sys; \
	print(f"cpython-{sys.version_info[0]}.{sys.version_info[1]}-{8 * struct.calcsize(\"P\")}bit")')"
CARGO = $(PYO3_ENV) cargo

.PHONY: test demo dev clean

$(PACKAGES): requirements-dev.txt
	@test -x "$(PYTHON)" || python3 -m venv "$(VENV)"
	"$(PYTHON)" -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	@touch "$@"

$(EXTENSION): $(PACKAGES) $(RUST_INPUTS)
	VIRTUAL_ENV="$(abspath $(VENV))" PATH="$(abspath $(VENV))/bin:$$PATH" \
		$(PYO3_ENV) maturin develop --release --quiet
	@touch "$@"

dev: $(EXTENSION)

demo: $(EXTENSION)
	"$(PYTHON)" -m gimbal_gym.demo

test: $(EXTENSION)
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings
	$(CARGO) test --release --workspace
	"$(VENV)/bin/ruff" check $(PY_DIRS)
	"$(VENV)/bin/ruff" format --check $(PY_DIRS)
	"$(PYTHON)" -m mypy.stubtest gimbal_gym._core
	"$(PYTHON)" -m pytest tests -q

clean:
	rm -rf "$(VENV)" target python/gimbal_gym/_core.*.so
