#!/usr/bin/env bash
# The test command: bootstrap (if needed), lint, then the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh test
# torch's threads slow down badly when another process holds a core: one thread each.
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
.venv/bin/ruff check .
.venv/bin/ruff format --check .
# A throwaway PostgreSQL server on loopback for the multi-worker tuning test, stopped on
# exit. If it cannot start, that test fails under CI and is skipped elsewhere.
if [ -z "${SATPOSE_TEST_POSTGRES_URL:-}" ]; then
  if pg_env=$(bash scripts/start_postgres.sh); then
    eval "$pg_env"
    trap 'bash scripts/start_postgres.sh stop "$SATPOSE_TEST_POSTGRES_DIR"' EXIT
  else
    echo "warning: no PostgreSQL test server (scripts/start_postgres.sh failed)" >&2
  fi
fi
.venv/bin/python -m pytest "$@"
