# safegil: every stage is one target; `make demo` and `make test` install what they need by themselves.
SHELL := /bin/bash
.DEFAULT_GOAL := help
VENV := .venv
BIN := $(VENV)/bin
OUT ?= outputs
DEVICE ?= auto
export HF_HUB_OFFLINE := 1
export PYTHONUNBUFFERED := 1

# uv from PATH, else the uv module of python3 (installed from PyPI on first use).
UV = $(shell command -v uv 2>/dev/null || echo python3 -m uv)

.PHONY: help setup test demo lint verify verify-paper bench clean

help:
	@echo "make demo          the pipeline on the embedded default, small and fast (installs first)"
	@echo "make test          the test suite (installs first)"
	@echo "make setup         create $(VENV) with uv from uv.lock"
	@echo "make verify        MPPI vs HJ on the Dubins car at the paper's settings -> $(OUT)/verify"
	@echo "make bench         MPPI throughput vs pytorch_mppi -> $(OUT)/bench"
	@echo "make lint          ruff"

setup: $(BIN)/safegil

$(BIN)/safegil: pyproject.toml uv.lock
	@command -v uv >/dev/null 2>&1 || python3 -m uv --version >/dev/null 2>&1 || python3 -m pip install --quiet uv
	$(UV) sync --frozen
	@touch $@

test: setup
	SAFEGIL_QUIET=1 $(BIN)/pytest -q

demo: setup
	$(BIN)/safegil verify dubins --out $(OUT)/demo/verify --device $(DEVICE) --overwrite
	@echo "demo outputs: $(OUT)/demo/verify (verify.json, verify_slice.png, verify.rrd); open with: $(BIN)/safegil view $(OUT)/demo/verify"

verify: setup
	$(BIN)/safegil verify dubins --out $(OUT)/verify --device $(DEVICE) --overwrite

bench: setup
	$(BIN)/safegil bench mppi --out $(OUT)/bench --overwrite

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf $(OUT) .pytest_cache
