#!/bin/sh
# The compose file's database: Debian's PostgreSQL 15 on the demcal image, run as the postgres user.
# The first start makes a cluster in $PGDATA (a volume) with the user and database demcal connects as, password
# $POSTGRES_PASSWORD; every start then runs postgres in the foreground, listening on the container's network
# (compose publishes no port of it: only the other services reach it).
set -eu
BIN=/usr/lib/postgresql/15/bin
PGDATA="${PGDATA:-/var/lib/postgresql/data}"
: "${POSTGRES_USER:=demcal}" "${POSTGRES_DB:=demcal}"
: "${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}"
if [ ! -s "$PGDATA/PG_VERSION" ]; then
  password_file=$(mktemp)
  printf '%s\n' "$POSTGRES_PASSWORD" >"$password_file"
  "$BIN/initdb" -D "$PGDATA" --username="$POSTGRES_USER" --pwfile="$password_file" \
    --auth-local=trust --auth-host=scram-sha-256 --encoding=UTF8 --locale=C.UTF-8 >/dev/null
  rm -f "$password_file"
  echo "host all all all scram-sha-256" >>"$PGDATA/pg_hba.conf"
  "$BIN/pg_ctl" -D "$PGDATA" -o "-c listen_addresses=''" -w start >/dev/null
  [ "$POSTGRES_DB" = postgres ] || "$BIN/createdb" --host=/run/postgresql --username="$POSTGRES_USER" "$POSTGRES_DB"
  "$BIN/pg_ctl" -D "$PGDATA" -m fast -w stop >/dev/null
  echo "demcal-postgres: made the cluster in $PGDATA (user and database $POSTGRES_USER / $POSTGRES_DB)"
fi
exec "$BIN/postgres" -D "$PGDATA" -c listen_addresses='*' -c unix_socket_directories=/run/postgresql "$@"
