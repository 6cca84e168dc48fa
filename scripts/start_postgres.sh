#!/usr/bin/env bash
# Start a throwaway PostgreSQL server on loopback (Debian's postgresql package) for the
# multi-worker tuning test, and print shell lines that export its SQLAlchemy URL:
#
#   eval "$(bash scripts/start_postgres.sh)"     # exports SATPOSE_TEST_POSTGRES_URL
#   ...                                          # and SATPOSE_TEST_POSTGRES_DIR
#   bash scripts/start_postgres.sh stop "$SATPOSE_TEST_POSTGRES_DIR"
#
# The cluster lives in a new temporary folder, listens on 127.0.0.1 on a free port and
# trusts local connections (it is for tests only). root cannot run postgres, so under
# root the server runs as the "postgres" user. Progress goes to stderr.
set -euo pipefail

as_pg() {
  if [ "$(id -u)" -eq 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}

bindir=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
if [ -z "$bindir" ] || [ ! -x "$bindir/pg_ctl" ]; then
  echo "start_postgres: PostgreSQL not installed (scripts/bootstrap.sh test installs it)" >&2
  exit 1
fi

if [ "${1:-}" = "stop" ]; then
  dir=${2:?usage: start_postgres.sh stop DIR}
  as_pg "$bindir/pg_ctl" -D "$dir/data" -m fast -w stop >/dev/null 2>&1 || true
  rm -rf "$dir"
  exit 0
fi

dir=$(mktemp -d "${TMPDIR:-/tmp}/satpose-pg.XXXXXX")
chmod 755 "$dir"
[ "$(id -u)" -eq 0 ] && chown postgres "$dir"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')

echo "start_postgres: initdb in $dir" >&2
as_pg "$bindir/initdb" -D "$dir/data" -U postgres --auth=trust -E UTF8 >"$dir/initdb.log" 2>&1 \
  || { cat "$dir/initdb.log" >&2; exit 1; }
as_pg "$bindir/pg_ctl" -D "$dir/data" -l "$dir/server.log" -w -t 60 \
  -o "-c listen_addresses=127.0.0.1 -p $port -k $dir -c fsync=off -c max_connections=50" start >&2 \
  || { cat "$dir/server.log" >&2; exit 1; }
as_pg "$bindir/createdb" -h 127.0.0.1 -p "$port" -U postgres satpose_test
echo "start_postgres: server on 127.0.0.1:$port" >&2

echo "export SATPOSE_TEST_POSTGRES_URL=postgresql+psycopg2://postgres@127.0.0.1:$port/satpose_test"
echo "export SATPOSE_TEST_POSTGRES_DIR=$dir"
