#!/usr/bin/env bash
# Create .venv and install satpose with everything it needs, from a bare machine.
# Usage: scripts/bootstrap.sh [test]   ("test" adds what the test suite needs:
# PostgreSQL for the multi-worker tuning test, Chromium for the report test).
# Idempotent: a second run installs nothing new.
set -euo pipefail
cd "$(dirname "$0")/.."

# System libraries: Mesa's EGL/llvmpipe for headless rendering.
pkgs=(libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)
if [ "${1:-}" = "test" ]; then
  pkgs+=(postgresql chromium)
fi
# A bare Debian's python3 comes without its venv module (ensurepip): python3-venv.
python=${PYTHON:-python3}
if ! "$python" -c "import ensurepip, venv" 2>/dev/null; then
  pkgs+=(python3 python3-venv)
fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing system packages: ${missing[*]}"
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# Python environment. torch/torchvision are pinned in pyproject.toml.
if [ ! -x .venv/bin/python ]; then
  echo "creating .venv with $($python --version)"
  "$python" -m venv .venv
fi
if ! .venv/bin/python -c "import satpose, torch, timm, moderngl, optuna, botorch" 2>/dev/null \
   || [ pyproject.toml -nt .venv/.satpose-installed ]; then
  echo "installing satpose and its Python dependencies into .venv (first run: a few minutes)"
  .venv/bin/python -m pip install -q --disable-pip-version-check -e ".[all,test]"
  touch .venv/.satpose-installed
fi
