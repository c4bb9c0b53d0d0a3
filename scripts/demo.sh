#!/usr/bin/env bash
# make demo: the main job on the embedded defaults, on a fresh clone (after `make setup` and
# `cargo build --workspace --bins`, which the Makefile runs first).
#   1. a first-person RGB-D recording made from real photos (MCAP), inspected;
#   2. compiled by rpx-build through the R+X pipeline: real MediaPipe hand tracking in Rust
#      decides the clips; a second build does nothing; verify re-hashes the store;
#   3. the simulated world: the robot's head-camera observation of a task and the task's
#      scripted oracle with its success check;
#   4. the whole loop on a synthetic long human recording with ground truth (rpx-eval quick):
#      record, compile, measure every stage, execute on the simulated Sawyer;
#   5. rpx-exec on that index against a new live observation (dry run).
set -euo pipefail
cd "$(dirname "$0")/.."

BIN=${CARGO_TARGET_DIR:-target}/debug
BUILD=$BIN/rpx-build
SIM=$BIN/rpx-sim
OUT=.rpx/demo
PY=.rpx/venv-perception/bin/python
mkdir -p "$OUT" datasets/photos

step() { printf '\n\033[1m== %s\033[0m\n' "$*"; }

step "1. A first-person RGB-D recording from real photos"
rm -rf "$OUT/frames"
"$PY" scripts/demo_frames.py "$OUT/frames"
"$BUILD" import-frames "$OUT/frames" -o datasets/photos/hand_on_table.mcap --fps 30
"$BUILD" inspect datasets/photos/hand_on_table.mcap

step "2. Compile it into a skill index (pipelines/rplusx.toml)"
"$BUILD" --index "$OUT/index" build --dataset datasets/photos.toml --pipeline pipelines/rplusx.toml
"$BUILD" --index "$OUT/index" ls --dataset photos
echo "-- again, with nothing changed:"
"$BUILD" --index "$OUT/index" build --dataset datasets/photos.toml --pipeline pipelines/rplusx.toml --no-progress
"$BUILD" --index "$OUT/index" verify

step "3. The simulated world (MuJoCo, Sawyer + Robotiq 2F-85)"
"$SIM" observe --task grasp_can --seed 1 -o "$OUT/observation.mcap"
"$BUILD" inspect "$OUT/observation.mcap"
"$SIM" oracle --task grasp_can --seed 1

step "4. The whole loop on synthetic human video with ground truth (rpx-eval quick)"
# rpx-sim record-human writes a long first-person RGB-D recording (4 tasks x 2 demos), rpx-build
# compiles it (device hand tracking -> clips -> stabilise -> hand3d -> descriptors -> captions ->
# embeddings), every stage is measured against the ground truth, and rpx-exec runs the commands
# on the simulated Sawyer. The report says what works and what does not yet.
EVAL=$BIN/rpx-eval
"$EVAL" quick --seed 1 --out "$OUT/eval" --work "$OUT/eval-work" --no-floors
sed -n '1,60p' "$OUT/eval/report.md"

step "5. rpx-exec on the compiled index (dry run: plan + safety, nothing moves)"
"$SIM" observe --task grasp_can --seed 7 -o "$OUT/observation_can.mcap"
if "$BIN/rpx-exec" --index "$OUT/eval-work/index" --dataset synthetic --backend dry-run \
     --observation "$OUT/observation_can.mcap" --plan-out "$OUT/plan.json" --rrd "$OUT/plan.rrd" "grasp the can"; then
  echo "plan written to $OUT/plan.json, its Rerun recording to $OUT/plan.rrd (rerun $OUT/plan.rrd)"
else
  echo "   rpx-exec stopped before any motion (see its message above): the embedded pipeline does not"
  echo "   yet turn every synthetic demo into a safe plan (issue 6)."
fi
echo
echo "demo done: index in $OUT/index, recordings in datasets/photos/"
