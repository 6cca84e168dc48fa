#!/usr/bin/env bash
# GPU check of the paper preset, one command on one GPU with 16 CPU cores, in about 10
# minutes: render a SPEED-layout set, train the paper preset for a few minutes, evaluate
# on held-out renders and print Table II (one row per pose method).
#
# The machine needs no network: it uses the Python that holds torch (CUDA), timm, OpenCV
# and ONNX Runtime, installs satpose from this folder without its pinned dependencies,
# and the wheels in .whl/ (fetched beforehand by scripts/gpu_wheels.sh) for the rest.
# Headless rendering is moderngl on EGL; NVIDIA's EGL libraries come from .gl/*.deb
# when that folder is there (see docs/training.md, "GPU").
#
#   OUT=/tmp/gpu-check bash scripts/gpu_check.sh [TRAIN_MINUTES]
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-5}
out=${OUT:-gpu-check}
source scripts/gpu_env.sh
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
$py -c "import torch; print('torch', torch.__version__, 'cuda', torch.cuda.is_available())"
t0=$(date +%s)
$py -m satpose render "$out/data" --train 6000 --test 200 --size 960x600 --seed 1201 \
  --workers 16 --no-progress
echo "render: $(( $(date +%s) - t0 )) s"
t1=$(date +%s)
$py -m satpose train "$out/data" --preset paper --out "$out/run" --minutes "$minutes" \
  --set data.workers=12 --set runtime.fit_to_minutes=true --no-progress
echo "train: $(( $(date +%s) - t1 )) s"
$py -m satpose evaluate "$out/run" "$out/data" --split test --device cuda
$py -m satpose export "$out/run" --onnx "$out/onnx"
$py -m satpose predict "$out/onnx" "$out/data/images/test" --out "$out/pred-onnx" >/dev/null
echo "total: $(( $(date +%s) - t0 )) s"
