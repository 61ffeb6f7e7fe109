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

SYSTEM ?= unicycle
EPISODES ?= 40
SEED ?= 0

.PHONY: help setup test demo lint verify bench bench-collect bench-write collect inspect clean

help:
	@echo "make demo          the pipeline on the embedded default, small and fast (installs first)"
	@echo "make test          the test suite (installs first)"
	@echo "make setup         create $(VENV) with uv from uv.lock"
	@echo "make verify        MPPI vs HJ on the Dubins car at the paper's settings -> $(OUT)/verify"
	@echo "make collect       guided + vanilla datasets (SYSTEM=$(SYSTEM) EPISODES=$(EPISODES)) -> $(OUT)/data"
	@echo "make inspect       guided vs vanilla statistics and plots -> $(OUT)/data/inspect"
	@echo "make bench         MPPI throughput vs pytorch_mppi -> $(OUT)/bench"
	@echo "make bench-collect 80 quadrotor demonstrations at the paper's settings, timed"
	@echo "make bench-write   dataset writing frames/s, fast path vs lerobot's default"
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
	$(BIN)/safegil collect --system unicycle --method mpc-safegil --episodes 20 --out $(OUT)/demo/data/guided --overwrite
	$(BIN)/safegil collect --system unicycle --method none --episodes 20 --out $(OUT)/demo/data/vanilla --overwrite
	$(BIN)/safegil inspect $(OUT)/demo/data/guided --against $(OUT)/demo/data/vanilla --out $(OUT)/demo/inspect --overwrite
	@echo
	@echo "demo outputs in $(OUT)/demo:"
	@echo "  verify/    MPPI vs HJ: verify.json, verify_slice.png, verify.rrd"
	@echo "  data/      guided and vanilla LeRobot datasets (each with safegil/recording.rrd)"
	@echo "  inspect/   inspect.json, inspect.png"
	@echo "open the recordings: $(BIN)/safegil view $(OUT)/demo/data/guided $(OUT)/demo/data/vanilla"

verify: setup
	$(BIN)/safegil verify dubins --out $(OUT)/verify --device $(DEVICE) --overwrite

bench: setup
	$(BIN)/safegil bench mppi --out $(OUT)/bench --overwrite

bench-collect: setup
	$(BIN)/safegil bench collect --out $(OUT)/bench_collect --overwrite

bench-write: setup
	$(BIN)/safegil bench write --out $(OUT)/bench_write --overwrite

collect: setup
	$(BIN)/safegil collect --system $(SYSTEM) --method mpc-safegil --episodes $(EPISODES) --seed $(SEED) --out $(OUT)/data/$(SYSTEM)_guided --overwrite
	$(BIN)/safegil collect --system $(SYSTEM) --method none --episodes $(EPISODES) --seed $(SEED) --out $(OUT)/data/$(SYSTEM)_vanilla --overwrite

inspect: setup
	$(BIN)/safegil inspect $(OUT)/data/$(SYSTEM)_guided --against $(OUT)/data/$(SYSTEM)_vanilla --out $(OUT)/data/inspect --overwrite

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf $(OUT) .pytest_cache
