#!/usr/bin/env bash
# Fine-tune a shipped model to another spacecraft, from a dataset `satpose render` made
# of it (--spacecraft NAME, or --mesh FILE [--keypoints FILE.json]; the dataset's
# spacecraft.json names the object, so no mesh flag is needed from here on):
#
#   bash scripts/fine_tune_spacecraft.sh DATA OUT [NAME]
#
# 1. CROPS (default 72,000) 160-px crops of DATA's object rendered at DATA's image size
#    in the APPEARANCE look (default speed; render --crops --spacecraft DATA), or with
#    CROPS=0 cut about the true boxes of DATA's training images (render --cut-from);
# 2. the pose network from WEIGHTS (default tango-quick) on them: backbone and keypoint
#    head (the head's last layer afresh when the keypoint count differs), then the
#    dual-channel transformer head on the frozen rest (configs/fine-tune/);
# 3. WEIGHTS's detector on DATA's renders;
# 4. the model shipped into OUT/NAME (default OUT/model: a folder that predict,
#    evaluate and export take), and Table II on DATA's test split when it has one.
#
# About 2 hours of training on one CPU core (stage lengths in the configs; the relay:
# 1.961 h) after the crops' rendering (about 25 minutes on one core beside a training
# run); with JOBS=2 the crops render on two cores and the detector trains beside the
# pose network (the relay: about 2 hours from the first crop to the evaluation).
# Resumable: rerun after a stop and finished stages are skipped (OUT/*/.done), the
# unfinished one resumes from its checkpoint. EXTRA is added to every `satpose train`
# (e.g. "--device cuda --set data.workers=8"); STAGES=N stops after N stages; DRY=1
# prints the commands. OUT/commands.txt keeps the commands, and the card lists them.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { sed -n 2,25p "$0" | sed 's/^# \{0,1\}//'; exit 2; }
data=$1
work=$2
name=${3:-model}
weights=${WEIGHTS:-tango-quick}
extra=${EXTRA:-}
stages=${STAGES:-99}
dry=${DRY:-}
read -r -a sp <<< "${SATPOSE:-.venv/bin/satpose}"  # the satpose command (may be "python3 -m satpose")
[ -n "$dry" ] || [ -d "$data" ] || { echo "error: $data: no such dataset folder" >&2; exit 2; }
mkdir -p "$work"
log="$work/commands.txt"
# shellcheck source=scripts/stages.sh
source scripts/stages.sh

: > "$log"
crops=${CROPS:-72000}
if [ "$crops" -gt 0 ]; then  # crops rendered of the object DATA records, at DATA's image size
  nu=$(sed -n 's/.*"Nu": *\([0-9]*\).*/\1/p' "$data/camera.json" 2> /dev/null || true)
  nv=$(sed -n 's/.*"Nv": *\([0-9]*\).*/\1/p' "$data/camera.json" 2> /dev/null || true)
  [ -n "$nu" ] && [ -n "$nv" ] || [ -n "$dry" ] || {
    echo "error: $data/camera.json: no image size (Nu, Nv); CROPS=0 cuts crops from DATA instead" >&2
    exit 2
  }
  rendered "$work/crops160" --crops "$crops" --crop-size 160 --spacecraft "$data" \
    --size "${nu:-NU}x${nv:-NV}" --appearance "${APPEARANCE:-speed}" --seed 21 --workers "${JOBS:-1}"
else
  rendered "$work/crops160" --cut-from "$data" --crop-size 160 --seed 21
fi

detector() {
  stage "$work/detector" "$data" --config configs/fine-tune/detector.yaml --weights "$weights"
}
if [ "${JOBS:-1}" -ge 2 ] && [ -z "$dry" ]; then
  detector > "$work/detector.log" 2>&1 &
  det_pid=$!
fi
stage "$work/kp160" "$work/crops160" --config configs/fine-tune/keypoints-160.yaml \
  --weights "$weights"
stage "$work/pose" "$work/crops160" --config configs/fine-tune/transformer-160.yaml \
  --weights "$work/kp160"
if [ -n "${det_pid:-}" ]; then
  wait "$det_pid" || { echo "error: the detector stage failed (see $work/detector.log)" >&2; exit 1; }
  n_stage=$((n_stage + 1))
else
  detector
fi

card=(--detector-from "$work/detector" --dest "$work/$name"
  --summary "$weights fine-tuned to this spacecraft by scripts/fine_tune_spacecraft.sh"
  --data "satpose render (the commands)")
run ship "$work/pose" "$name" "${card[@]}" --commands "$log"
if grep -qs '"filename"' "$data/test.json"; then  # a SPEED-layout test split with images
  run evaluate "$work/$name" "$data" --split test --out "$work/eval" --overwrite
  [ -n "$dry" ] || "${sp[@]}" ship "$work/pose" "$name" "${card[@]}" --commands "$log" \
    --metrics "$work/eval/metrics.json"
fi
echo "the model: $work/$name (satpose predict $work/$name IMAGES); Table II: $work/eval"
