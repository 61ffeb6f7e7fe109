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


.PHONY: help setup test demo reproduce-quadrotor reproduce-quadruped qp-data qp-noise-data qp-study qp-verify reproduce-racing race-filter lint verify bench bench-collect bench-write bench-train collect inspect clean

help:
	@echo "make demo          the whole pipeline on the embedded default, small and fast (installs first)"
	@echo "make reproduce-quadrotor  the paper-scale quadrotor study with its report"
	@echo "make reproduce-racing     the F1TENTH racing study (Sec. IV-C) with its report"
	@echo "make reproduce-quadruped  the quadruped case study (Sec. IV-B: Fig. 3c, Table I) with its report"
	@echo "make test          the test suite (installs first)"
	@echo "make setup         create $(VENV) with uv from uv.lock"
	@echo "make verify        MPPI vs HJ on the Dubins car at the paper's settings -> $(OUT)/verify"
	@echo "make collect       guided + vanilla datasets (SYSTEM=$(SYSTEM) EPISODES=$(EPISODES)) -> $(OUT)/data"
	@echo "make inspect       guided vs vanilla statistics and plots -> $(OUT)/data/inspect"
	@echo "make bench         MPPI throughput vs pytorch_mppi -> $(OUT)/bench"
	@echo "make bench-collect 80 quadrotor demonstrations at the paper's settings, timed"
	@echo "make bench-write   dataset writing frames/s, fast path vs lerobot's default"
	@echo "make bench-train   training steps/s through lerobot's loop, in-memory batches vs lerobot's default"
	@echo "make lint          ruff"

setup: $(BIN)/safegil

# Bytecode is compiled once at install: where PYTHONDONTWRITEBYTECODE is set, every command would otherwise
# recompile torch and lerobot on import (tens of seconds each), and safegil's own modules (a tenth of a second
# before any error can be printed; a source edited later is recompiled in memory, as Python always does).
$(BIN)/safegil: pyproject.toml uv.lock
	@command -v uv >/dev/null 2>&1 || python3 -m uv --version >/dev/null 2>&1 || python3 -m pip install --quiet uv
	$(UV) sync --frozen --compile-bytecode
	$(BIN)/python -m compileall -q safegil_data pipelines policies
	@touch $@

test: setup
	SAFEGIL_QUIET=1 $(BIN)/pytest -q

DEMO := $(OUT)/demo
DEMO_STEPS ?= 1500

demo: setup
	$(BIN)/safegil verify dubins --out $(DEMO)/verify --n-states 20000 --device $(DEVICE) --overwrite
	$(BIN)/safegil collect --system unicycle --method mpc-safegil --episodes 40 --out $(DEMO)/data/guided --overwrite
	$(BIN)/safegil collect --system unicycle --method none --episodes 40 --out $(DEMO)/data/vanilla --overwrite
	$(BIN)/safegil inspect $(DEMO)/data/guided --against $(DEMO)/data/vanilla --out $(DEMO)/inspect --overwrite
	$(BIN)/safegil train --dataset $(DEMO)/data/guided --out $(DEMO)/train/guided --steps $(DEMO_STEPS) --overwrite
	$(BIN)/safegil train --dataset $(DEMO)/data/vanilla --out $(DEMO)/train/vanilla --steps $(DEMO_STEPS) --overwrite
	$(BIN)/safegil eval --policy $(DEMO)/train/guided --system unicycle --starts 20 --out $(DEMO)/runs/guided --overwrite
	$(BIN)/safegil eval --policy $(DEMO)/train/vanilla --system unicycle --starts 20 --out $(DEMO)/runs/vanilla --overwrite
	$(BIN)/safegil eval --policy expert --system unicycle --starts 20 --out $(DEMO)/runs/expert --overwrite
	$(BIN)/safegil report --runs $(DEMO)/runs --out $(DEMO)/report --overwrite
	@echo
	@echo "demo outputs in $(DEMO):"
	@echo "  verify/    MPPI vs HJ on the Dubins car: verify.json, verify_slice.png, verify.rrd"
	@echo "  data/      guided and vanilla LeRobot datasets (each with safegil/recording.rrd); inspect/ compares them"
	@echo "  train/     lerobot checkpoints; runs/ eval metrics.json and eval.rrd"
	@echo "  report/    report.md, report.png"
	@echo "recordings: $(BIN)/safegil view $(DEMO)/data/guided $(DEMO)/data/vanilla $(DEMO)/runs"

# The paper-scale quadrotor study (Sec. IV-D): 80 demonstrations, five methods (DART: REPRO_DART_ROUNDS rounds of
# 80 / REPRO_DART_ROUNDS), 10 training seeds (the paper's),
# evaluated on the shipped test scene (100 starts; 4D model and 6-DoF MuJoCo) and on a suite of unseen scenes
# from the training distribution (SUITE_SCENES x SUITE_STARTS, 4D model).
# Torch runs on one thread per process: the MLP is small and, on 2 cores, two busy processes thrash.
REPRO := $(OUT)/reproduce_quadrotor
REPRO_SEEDS ?= 0,1,2,3,4,5,6,7,8,9
REPRO_STEPS ?= 2000
SUITE_SCENES ?= 20
SUITE_STARTS ?= 20
SCENE_SEED ?= 0
METHODS := none mpc-safegil gaussian uniform dart
REPRO_DART_ROUNDS ?= 4

# One target per method (quad-none, quad-mpc-safegil, ..., quad-expert): `make -j2 reproduce-quadrotor` runs two
# at a time. Every run writes only its own directories, and the result does not depend on the order.
QUAD_RUNS := $(METHODS:%=quad-%) quad-expert

reproduce-quadrotor: $(QUAD_RUNS)
	$(BIN)/safegil report --runs $(REPRO)/runs --out $(REPRO)/report --overwrite

quad-%: export OMP_NUM_THREADS := 1
quad-%: setup
	@if [ $* = expert ]; then p=expert; else \
	  $(BIN)/safegil collect --system quadrotor --method $* --seed $(SEED) --out $(REPRO)/data/$* \
	    $(if $(filter $*,dart),--episodes $$((80 / $(REPRO_DART_ROUNDS))) --rounds $(REPRO_DART_ROUNDS),--episodes 80) \
	    --overwrite --no-record && \
	  $(BIN)/safegil train --dataset $(REPRO)/data/$* --out $(REPRO)/train/$* --seeds $(REPRO_SEEDS) \
	    --steps $(REPRO_STEPS) --overwrite || exit 1; \
	  p=$(REPRO)/train/$*; fi; \
	for d in model mujoco; do \
	  $(BIN)/safegil eval --policy $$p --system quadrotor --starts 100 --dynamics $$d --out $(REPRO)/runs/$$d/$* \
	    --overwrite --no-record || exit 1; \
	done; \
	$(BIN)/safegil eval --policy $$p --system quadrotor --scenes $(SUITE_SCENES) --scene-seed $(SCENE_SEED) \
	  --starts $(SUITE_STARTS) --out $(REPRO)/runs/suite/$* --overwrite --no-record

# The F1TENTH racing study (Sec. IV-C): five methods, 10 training seeds, on the shipped training track (two laps
# from 100 random starts), the unseen test track (one lap), with and without the predictive safety filter (H = 50
# steps, predicted at 10 Hz) for BC and MPC-SafeGIL, and a suite of unseen tracks: the test track and two more
# made for it (triangle, clover), one lap each. DAgger and DART get the same number of episodes in all, over their
# rounds.
RACE := $(OUT)/reproduce_racing
RACE_SEEDS ?= 0,1,2,3,4,5,6,7,8,9
RACE_STEPS ?= 1000
RACE_EPISODES ?= 12
RACE_ROUNDS ?= 3
RACE_HIDDEN ?= 256,256
RACE_STARTS ?= 100
RACE_METHODS := none mpc-safegil gaussian uniform dagger dart
RACE_ROUND_METHODS := dagger dart
TRACKS := safegil_data/assets/tracks
TEST_TRACK := $(TRACKS)/test_centerline.csv
SUITE_TRACKS := --track $(TEST_TRACK) --track $(TRACKS)/triangle_centerline.csv --track $(TRACKS)/clover_centerline.csv
# Optionally one more unseen track, e.g. the real F1TENTH Spielberg centerline:
#   make reproduce-racing RACE_REAL_TRACK=../shared/data/f1tenth_racetracks/Spielberg/Spielberg_centerline.csv
RACE_REAL_TRACK ?=

# One target per method (race-none, ..., race-dagger, race-expert) and the safety-filter runs (race-filter, after
# race-none and race-mpc-safegil): `make -j2 reproduce-racing` runs two at a time.
RACE_RUNS := $(RACE_METHODS:%=race-%) race-expert race-filter

reproduce-racing: $(RACE_RUNS)
	$(BIN)/safegil report --runs $(RACE)/runs --out $(RACE)/report --overwrite

race-filter: race-none race-mpc-safegil
race-filter: export OMP_NUM_THREADS := 1
race-filter: setup
	for m in none mpc-safegil; do \
	  $(BIN)/safegil eval --policy $(RACE)/train/$$m --system racecar --track $(TEST_TRACK) --laps 1 \
	    --starts $(RACE_STARTS) --safety-filter --filter-every 10 --out $(RACE)/runs/test_track_filter/$$m \
	    --overwrite --no-record || exit 1; \
	done

race-%: export OMP_NUM_THREADS := 1
race-%: setup
	@if [ $* = expert ]; then p=expert; else \
	  if [ -n "$(filter $*,$(RACE_ROUND_METHODS))" ]; then n=$$(( $(RACE_EPISODES) / $(RACE_ROUNDS) )); \
	  else n=$(RACE_EPISODES); fi; \
	  $(BIN)/safegil collect --system racecar --method $* --episodes $$n --rounds $(RACE_ROUNDS) \
	    --dagger-steps $(RACE_STEPS) --dagger-hidden $(RACE_HIDDEN) --seed $(SEED) --out $(RACE)/data/$* --overwrite && \
	  $(BIN)/safegil train --dataset $(RACE)/data/$* --out $(RACE)/train/$* --seeds $(RACE_SEEDS) \
	    --steps $(RACE_STEPS) --hidden $(RACE_HIDDEN) --overwrite || exit 1; \
	  p=$(RACE)/train/$*; fi; \
	$(BIN)/safegil eval --policy $$p --system racecar --starts $(RACE_STARTS) \
	  --out $(RACE)/runs/train_track/$* --overwrite --no-record && \
	$(BIN)/safegil eval --policy $$p --system racecar --track $(TEST_TRACK) --laps 1 \
	  --starts $(RACE_STARTS) --out $(RACE)/runs/test_track/$* --overwrite --no-record && \
	$(BIN)/safegil eval --policy $$p --system racecar $(SUITE_TRACKS) --laps 1 \
	  --starts $(RACE_STARTS) --out $(RACE)/runs/suite/$* --overwrite --no-record || exit 1; \
	if [ -n "$(RACE_REAL_TRACK)" ]; then \
	  $(BIN)/safegil eval --policy $$p --system racecar --track $(RACE_REAL_TRACK) --laps 1 \
	    --starts 50 --out $(RACE)/runs/real_track/$* --overwrite --no-record; fi

# The quadruped case study (Sec. IV-B, Fig. 3c and Table I): the Go1-class robot in MuJoCo, the adversary rolling
# out the robot itself. Collections use both cores (the MuJoCo pool) and run one at a time; BC and MPC-SafeGIL at
# d_bar_max = 0.7 u_bar give Fig. 3c from their first 20, 40, 60 and 80 demonstrations, 0.3 and 0.5 add Table I.
# Every policy is evaluated on the shipped test scene (QP_STARTS equally spaced starts) and on a suite of unseen
# scenes from the training distribution (QP_SUITE_SCENES x QP_SUITE_STARTS); the report reads all of them.
QP := $(OUT)/reproduce_quadruped
QP_SEEDS ?= 0,1,2,3,4,5,6,7,8,9
# GAIL's seeds: each is about 5 minutes of robot experience here
QP_GAIL_SEEDS ?= 0,1,2,3,4
QP_STEPS ?= 2000
QP_DEMOS ?= 20 40 60 80
QP_STARTS ?= 20
QP_SUITE_SCENES ?= 10
QP_SUITE_STARTS ?= 10
QP_DBARS ?= 0.3 0.5
QP_DBAR_EPISODES ?= 80
QP_NOISE_METHODS ?= gaussian uniform dart
QP_GAIL_DEMOS ?= $(QP_DEMOS)
QP_GAIL_STEPS ?= 300000
QP_DART_ROUNDS ?= 4

# One target per policy (qp-run-none-20, ..., qp-run-mpc-safegil-d0.3-80, qp-run-expert): `make -j2 qp-study`
# trains and evaluates two at a time (one torch thread each); the data are made first, one collection at a time.
QP_RUNS := $(foreach m,none mpc-safegil,$(foreach n,$(QP_DEMOS),qp-run-$(m)-$(n))) \
  $(foreach d,$(QP_DBARS),qp-run-mpc-safegil-d$(d)-$(QP_DBAR_EPISODES)) \
  $(foreach m,$(QP_NOISE_METHODS),qp-run-$(m)-80) $(foreach n,$(QP_GAIL_DEMOS),qp-gail-$(n)) qp-run-expert

reproduce-quadruped: qp-data
	$(MAKE) --no-print-directory -j2 qp-study

qp-study: $(QP_RUNS)
	$(BIN)/safegil report --runs $(QP)/runs --out $(QP)/report --overwrite
	$(BIN)/safegil report $(foreach e,test_scene suite,--runs $(QP)/runs/$(e)/expert \
	  $(foreach m,none mpc-safegil,$(foreach n,$(QP_DEMOS),--runs $(QP)/runs/$(e)/$(m)-$(n))) \
	  $(foreach n,$(QP_GAIL_DEMOS),--runs $(QP)/runs/$(e)/gail-$(n))) --out $(QP)/report_fig4 --overwrite

# qp-run-<dataset>-<N>: the first N demonstrations of data/<dataset>, QP_SEEDS training seeds, both evaluations.
qp-eval = $(BIN)/safegil eval --policy $(1) --system quadruped --starts $(QP_STARTS) --out $(QP)/runs/test_scene/$(2) \
	  --overwrite --no-record && \
	$(BIN)/safegil eval --policy $(1) --system quadruped --scenes $(QP_SUITE_SCENES) --scene-seed 0 \
	  --starts $(QP_SUITE_STARTS) --out $(QP)/runs/suite/$(2) --overwrite --no-record

qp-run-%: export OMP_NUM_THREADS := 1
qp-run-%: setup
	@name=$*; if [ $$name = expert ]; then p=expert; else \
	  $(BIN)/safegil train --dataset $(QP)/data/$${name%-*} --episodes $${name##*-} --out $(QP)/train/$$name \
	    --seeds $(QP_SEEDS) --steps $(QP_STEPS) --overwrite || exit 1; p=$(QP)/train/$$name; fi; \
	$(call qp-eval,$$p,$$name)

# qp-gail-<N> (Fig. 4): GAIL from the first N expert demonstrations (the BC data), QP_GAIL_STEPS transitions of
# the robot per seed, QP_GAIL_SEEDS seeds.
qp-gail-%: export OMP_NUM_THREADS := 1
qp-gail-%: setup
	$(BIN)/safegil train --method gail --dataset $(QP)/data/none --episodes $* --env-steps $(QP_GAIL_STEPS) \
	  --out $(QP)/train/gail-$* --seeds $(QP_GAIL_SEEDS) --overwrite
	$(call qp-eval,$(QP)/train/gail-$*,gail-$*)

# The budget adversary against the paper's setting, both through the robot (200 states; about 50 min here).
qp-verify: setup
	$(BIN)/safegil verify full-order --system quadruped --n-states 200 --budget-samples 32 --budget-horizon 10 \
	  --budget-top-k 5 --out $(QP)/verify --overwrite

qp-data: setup
	$(BIN)/safegil bench quadruped --out $(QP)/bench --overwrite
	$(BIN)/safegil collect --system quadruped --method none --episodes 80 --seed $(SEED) --out $(QP)/data/none --overwrite
	$(BIN)/safegil collect --system quadruped --method mpc-safegil --episodes 80 --seed $(SEED) \
	  --out $(QP)/data/mpc-safegil --overwrite
	$(MAKE) --no-print-directory qp-noise-data
	@set -e; for d in $(QP_DBARS); do \
	  $(BIN)/safegil collect --system quadruped --method mpc-safegil --d-bar-max $$d --episodes $(QP_DBAR_EPISODES) \
	    --seed $(SEED) \
	    --out $(QP)/data/mpc-safegil-d$$d --overwrite --no-record; done
	$(BIN)/safegil inspect $(QP)/data/mpc-safegil --against $(QP)/data/none --out $(QP)/inspect --overwrite

# Fig. 5's baselines at 80 demonstrations: Gaussian and uniform noise, and DART (QP_DART_ROUNDS rounds of
# 80 / QP_DART_ROUNDS episodes each, round 0 being the expert's own).
qp-noise-data: export OMP_NUM_THREADS := 1
qp-noise-data: setup
	@set -e; for m in $(filter-out dart,$(QP_NOISE_METHODS)); do \
	  $(BIN)/safegil collect --system quadruped --method $$m --episodes 80 --seed $(SEED) \
	    --out $(QP)/data/$$m --overwrite --no-record; done
	$(if $(filter dart,$(QP_NOISE_METHODS)),$(BIN)/safegil collect --system quadruped --method dart \
	  --rounds $(QP_DART_ROUNDS) --episodes $$((80 / $(QP_DART_ROUNDS))) --seed $(SEED) \
	  --out $(QP)/data/dart --overwrite --no-record)

verify: setup
	$(BIN)/safegil verify dubins --out $(OUT)/verify --device $(DEVICE) --overwrite

bench: setup
	$(BIN)/safegil bench mppi --out $(OUT)/bench --overwrite

bench-collect: setup
	$(BIN)/safegil bench collect --out $(OUT)/bench_collect --overwrite

bench-train: setup
	$(BIN)/safegil bench train --out $(OUT)/bench_train --overwrite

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
