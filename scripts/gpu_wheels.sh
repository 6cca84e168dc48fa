#!/usr/bin/env bash
# Fetch (on a machine with PyPI access) the wheels that scripts/gpu_check.sh installs on a
# GPU machine without network whose Python 3.12 already has torch, timm, OpenCV and ONNX
# Runtime: satpose's remaining pure dependencies and moderngl. Writes them into .whl/.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p .whl
plat=(--platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
for pkg in moderngl glcontext pydantic pydantic-core annotated-types typing-inspection kornia kornia-rs; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
    --implementation cp "${plat[@]}" -d .whl "$pkg"
done
ls -l .whl
