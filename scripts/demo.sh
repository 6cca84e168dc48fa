#!/usr/bin/env bash
# The main job: bootstrap (if needed), then run it on built-in synthetic data.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/satpose validate --example "${1:-example-data}"
