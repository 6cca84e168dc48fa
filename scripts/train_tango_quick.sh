#!/usr/bin/env bash
# Rebuild the shipped model tango-quick from nothing with satpose's own commands: the
# data (satpose render), every training stage (satpose train, one config each under
# configs/tango-quick/), an evaluation and `satpose ship`. CPU: about 20 hours on one
# core per stage, resumable: rerun the script after a stop and it goes on where it
# stopped (each finished stage leaves RUN/.done and is skipped; an unfinished one
# resumes from its checkpoint).
#
#   WORK=work/tango-quick bash scripts/train_tango_quick.sh            # CPU
#   WORK=... EXTRA="--device cuda --set data.workers=8" bash scripts/train_tango_quick.sh
#
# EXTRA is added to every `satpose train` (hardware only: device, loader workers,
# threads); STAGES=N stops after the first N stages (e.g. STAGES=1 to check the first
# one); DRY=1 prints the commands without running any. Every command run is appended
# to $WORK/commands.txt, which `satpose ship` writes into the model card.
set -euo pipefail
cd "$(dirname "$0")/.."
work=${WORK:-work/tango-quick}
extra=${EXTRA:-}
stages=${STAGES:-99}
read -r -a sp <<< "${SATPOSE:-.venv/bin/satpose}"  # the satpose command (may be "python3 -m satpose")
mkdir -p "$work"
log="$work/commands.txt"
dry=${DRY:-}
# shellcheck source=scripts/stages.sh
source scripts/stages.sh

: > "$log"
# -- data --------------------------------------------------------------------------------
rendered "$work/crops128" --crops 72000 --crop-size 128 --seed 11
rendered "$work/val128" --crops 500 --crop-size 128 --seed 12
rendered "$work/val160" --crops 500 --crop-size 160 --seed 12
rendered "$work/renders" --train 72000 --size 960x600 --seed 2001 --workers 0 --no-progress
rendered "$work/crops160" --cut-from "$work/renders" --crop-size 160 --seed 21
rendered "$work/test" --test 1000 --size 960x600 --seed 9001 --workers 0 --no-progress

# -- pose network ---------------------------------------------------------------------------
stage "$work/kp128" "$work/crops128" --config configs/tango-quick/keypoints-128.yaml \
  --set data.val_data="$work/val128"
stage "$work/tq128" "$work/crops128" --config configs/tango-quick/transformer-128.yaml \
  --set data.val_data="$work/val128" --weights "$work/kp128"
stage "$work/kp160" "$work/crops160" --config configs/tango-quick/keypoints-160.yaml \
  --set data.val_data="$work/val160" --weights "$work/tq128"
stage "$work/mined160" "$work/crops160" --config configs/tango-quick/mined-160.yaml \
  --set data.val_data="$work/val160" --weights "$work/kp160"
stage "$work/pose" "$work/crops160" --config configs/tango-quick/transformer-160.yaml \
  --set data.val_data="$work/val160" --weights "$work/mined160"

# -- detector --------------------------------------------------------------------------------
stage "$work/det1" "$work/renders" --config configs/tango-quick/detector.yaml
stage "$work/det2" "$work/renders" --config configs/tango-quick/detector-ft.yaml \
  --weights "$work/det1"
stage "$work/det3" "$work/renders" --config configs/tango-quick/detector-ft.yaml \
  --weights "$work/det2" --set optim.detector_lr=5e-4 --set optim.steps=6430
stage "$work/detector" "$work/renders" --config configs/tango-quick/detector-ft.yaml \
  --weights "$work/det3" --set optim.detector_lr=3e-4 --set optim.steps=12073

# -- the model -------------------------------------------------------------------------------
card=(--detector-from "$work/detector" --dest "$work/tango-quick"
  --summary "the quick preset's networks, rebuilt by scripts/train_tango_quick.sh"
  --data "satpose render (the commands)")
run ship "$work/pose" tango-quick "${card[@]}" --commands "$log"
run evaluate "$work/tango-quick" "$work/test" --split test --out "$work/eval" --overwrite
[ -n "$dry" ] || "${sp[@]}" ship "$work/pose" tango-quick "${card[@]}" --commands "$log" \
  --metrics "$work/eval/metrics.json"
echo "the model: $work/tango-quick (copy into satpose/zoo/ to ship it); Table II: $work/eval"
