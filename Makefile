# rpx — the two commands a fresh clone needs are `make demo` and `make test`.
# Everything they need (Debian packages, Python environments, converted models) is installed by
# `make setup`, which both run first; it is idempotent and cached by content hash.

SHELL := /bin/bash
CARGO ?= cargo
RPX_DIR := $(CURDIR)/.rpx
# MuJoCo's shared library from the pinned `mujoco` wheel, linked by mujoco-rs (prepared by setup).
export MUJOCO_DYNAMIC_LINK_DIR := $(RPX_DIR)/mujoco/lib
export LD_LIBRARY_PATH := $(RPX_DIR)/mujoco/lib:$(LD_LIBRARY_PATH)
export MUJOCO_GL ?= egl
export RPX_MODELS := $(RPX_DIR)/models/manifest.toml
export RPX_DIR

.PHONY: setup build test demo bench eval eval-quick clean help

help:
	@echo "make demo   - run the main job on the embedded defaults"
	@echo "make test   - set up everything and run the whole test suite"
	@echo "make bench  - run the benchmarks (prints tables)"
	@echo "make eval-quick - stage metrics + a small sim Table 1 and ablations (eval/report.md); fails below the floors"
	@echo "make eval   - the full report: 8 tasks, Table 1 with 10 trials per task, ablations (eval/full/report.md)"
	@echo "make setup  - install apt packages, Python environments and models into .rpx/ (cached)"

setup:
	@bash setup/setup.sh

build: setup
	$(CARGO) build --workspace --bins

test: build
	$(CARGO) test --workspace --no-fail-fast

demo: build
	@bash scripts/demo.sh

bench: setup
	$(CARGO) bench --workspace

# Records a small synthetic recording, compiles it, measures every stage against its ground truth,
# runs a small simulated Table 1 (geometric, replay baseline, ground-truth oracle) and the
# ablations (Z, distractors, hard language, learning in succession), and exits non-zero when a
# metric is below its floor (eval/src/floors.rs). EVAL_ARGS adds options, e.g.
# EVAL_ARGS="--exec-floor 0.7" (the geometric imitator's mean success; 0.6 by default) or EVAL_ARGS="--llm-url http://host:8000/v1 --llm-model NAME".
eval-quick: build
	$(CARGO) run --quiet -p rpx-eval --bin rpx-eval -- quick --seed 1 --out eval/ $(EVAL_ARGS)

# The full report (release build; about an hour on 2 cores): 8 tasks × 10 demos, Table 1 with 10
# scene seeds per task, the ablations with 5.
eval: setup
	$(CARGO) build --release --workspace --bins
	$(CARGO) run --release --quiet -p rpx-eval --bin rpx-eval -- full --seed 1 --out eval/full/ $(EVAL_ARGS)

clean:
	$(CARGO) clean
	rm -rf .rpx
