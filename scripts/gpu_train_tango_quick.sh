#!/usr/bin/env bash
# Rebuild the shipped model tango-quick on one GPU with 16 CPU cores: the same commands
# as on a CPU (scripts/train_tango_quick.sh, the ones the model card lists), with the
# training on the GPU and the data loaded by 12 worker processes. Resumable: rerun it.
#
# The machine needs no network (see scripts/gpu_check.sh for what it must hold).
#   WORK=/tmp/tango bash scripts/gpu_train_tango_quick.sh
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/gpu_env.sh
export SATPOSE="$py -m satpose"
export EXTRA="${EXTRA:---device cuda --set data.workers=12 --set runtime.threads=2}"
exec bash scripts/train_tango_quick.sh
