#!/usr/bin/env bash
# Train the shipped model tango-quick on one GPU with 16 CPU cores in about 10 minutes:
# the quick preset's networks with the long recipe (configs/tango-quick-long.yaml), a
# large batch and the schedule fitted to the minutes given; then score it on 200 renders
# of a seed used for nothing else and write the shipped-model folder (config, weights,
# card.json) into $OUT/tango-quick, ready to copy into satpose/zoo/.
#
# The machine needs no network (see scripts/gpu_check.sh for what it must hold).
#   OUT=/tmp/out bash scripts/gpu_train_tango_quick.sh [TRAIN_MINUTES]
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-7}
out=${OUT:-gpu-tango}
work=${WORK:-/tmp/satpose-gpu}
source scripts/gpu_env.sh
t0=$(date +%s)
$py -m satpose render "$work/tango20k" --train 20000 --test 0 --size 960x600 --seed 2001 \
  --workers 0 --no-progress
$py -m satpose render "$work/test" --train 0 --test 200 --size 960x600 --seed 4242 \
  --workers 0 --no-progress
echo "render: $(( $(date +%s) - t0 )) s"
cmd=(train "$work/tango20k" --preset quick --config configs/tango-quick-long.yaml
  --out "$work/run" --minutes "$minutes" --device cuda --no-progress
  --set data.batch_size=128 --set optim.lr=4e-3 --set optim.detector_lr=8e-3
  --set data.workers=14 --set runtime.threads=2 --set runtime.fit_to_minutes=true
  --set runtime.amp=true)
$py -m satpose "${cmd[@]}"
echo "train: $(( $(date +%s) - t0 )) s"
$py -m satpose evaluate "$work/run" "$work/test" --split test --device cuda --out "$work/eval"
$py -m satpose.zoo.ship "$work/run" tango-quick --dest "$out/tango-quick" \
  --summary "the quick preset's networks (edge detector; MobileNetV3-small pose network with the transformer and keypoint heads), trained on one GPU" \
  --data "20,000 renders: satpose render DATA --train 20000 --size 960x600 --seed 2001" \
  --command "satpose ${cmd[*]//$work\//}" --metrics "$work/eval/metrics.json"
cp "$work/run/history.csv" "$out/tango-quick/"
echo "total: $(( $(date +%s) - t0 )) s"
