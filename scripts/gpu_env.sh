# Sourced by the GPU scripts (gpu_check.sh, gpu_train_tango_quick.sh): NVIDIA's EGL
# libraries from .gl/*.deb and the wheels from .whl/ (scripts/gpu_wheels.sh) when
# those folders are there, then satpose from this folder on PYTHONPATH; sets $py.
if ls .gl/*.deb >/dev/null 2>&1; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
fi
if ls .whl/*.whl >/dev/null 2>&1; then
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/satpose-site .whl/*.whl
  export PYTHONPATH=/tmp/satpose-site
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
py=python3
