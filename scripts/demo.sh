#!/usr/bin/env bash
# The main job: bootstrap (if needed), then render, train, evaluate and report on
# built-in synthetic data (about 20 minutes on 2 CPU cores). Rerun to resume.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/satpose demo "${1:-satpose-demo}"
