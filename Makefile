# gimbal-gym developer entry points. Needs Rust (cargo) and Python 3.11 (python3 -m venv).
#
#   make demo   set up .venv with the demo's packages only (requirements-demo.txt: no torch),
#               build the release extension, run python -m gimbal_gym.tools.demo
#               (throughput) and gimbal-gym reproduce (the paper's experiments, out/reproduce)
#   make test   set up with every tool (requirements-dev.txt), then Rust fmt/clippy/tests,
#               ruff, the stub check, mypy and pytest
#   make dev    set up the demo's packages and (re)build the extension only
#   make bench  set up, then gimbal-gym bench --out out/throughput (throughput vs the peers, ~6 min)
#   make clean  remove .venv and the built extension (cargo clean removes target/)
#
# Set-up is incremental: .venv is created once and reused, packages are reinstalled only
# when requirements-demo.txt or requirements-dev.txt changes, the extension is rebuilt
# only when Rust sources, manifests or pyproject.toml change.

SHELL := bash
.SHELLFLAGS := -euo pipefail -c
.DEFAULT_GOAL := test

VENV ?= .venv
PYTHON := $(VENV)/bin/python
DEMO_PACKAGES := $(VENV)/.installed-demo-requirements
PACKAGES := $(VENV)/.installed-requirements
EXTENSION := $(VENV)/.built-extension
RUST_INPUTS := Cargo.toml Cargo.lock pyproject.toml \
	$(shell find crates -name '*.rs' -o -name Cargo.toml)
PY_DIRS := $(wildcard python tests benchmarks examples)

# cargo and maturin must see the same PyO3 configuration, or each would invalidate the
# other's build of pyo3 (its build script reruns when these change). The venv's Python is
# the python3 that created it.
export PYO3_PYTHON := $(abspath $(PYTHON))
export PYO3_BUILD_EXTENSION_MODULE := 1
export PYO3_ENVIRONMENT_SIGNATURE := $(shell python3 -c 'import struct, sys; \
	print("cpython-%d.%d-%dbit" % (*sys.version_info[:2], 8 * struct.calcsize("P")))')

.PHONY: test demo dev bench clean

# The demo's few packages (requirements-demo.txt), then everything the checks need on top.
$(DEMO_PACKAGES): requirements-demo.txt
	@test -x "$(PYTHON)" || python3 -m venv "$(VENV)"
	"$(PYTHON)" -m pip install --quiet --disable-pip-version-check -r requirements-demo.txt
	@touch "$@"

$(PACKAGES): $(DEMO_PACKAGES) requirements-dev.txt
	"$(PYTHON)" -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
	@touch "$@"

# The extension is an abi3 module (_core.abi3.so); Python would import a version-tagged
# _core.cpython-*.so left by an older build in its place, so that goes first.
$(EXTENSION): $(DEMO_PACKAGES) $(RUST_INPUTS)
	rm -f python/gimbal_gym/_core.cpython-*.so
	VIRTUAL_ENV="$(abspath $(VENV))" PATH="$(abspath $(VENV))/bin:$$PATH" \
		maturin develop --release --quiet
	@touch "$@"

dev: $(EXTENSION)

demo: $(EXTENSION)
	"$(PYTHON)" -m gimbal_gym.tools.demo
	"$(VENV)/bin/gimbal-gym" reproduce --out out/reproduce
	@echo "The paper reproduced: $(abspath out/reproduce)/report.md (committed copy: docs/reproduce/report.md)"

bench: $(PACKAGES) $(EXTENSION)
	"$(VENV)/bin/gimbal-gym" bench --out out/throughput

test: $(PACKAGES) $(EXTENSION)
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings
	cargo test --profile checks --workspace --exclude gimbal-py
	"$(VENV)/bin/ruff" check $(PY_DIRS)
	"$(VENV)/bin/ruff" format --check $(PY_DIRS)
	"$(PYTHON)" -m mypy.stubtest gimbal_gym._core
	"$(PYTHON)" -m mypy
	"$(PYTHON)" -m pytest tests -q -n 2 --dist loadfile

clean:
	rm -rf "$(VENV)" python/gimbal_gym/_core.*.so
