#!/usr/bin/env bash
# A throw-away PostgreSQL server for the tests (and for trying labtool on a server by hand):
#
#   scripts/pg_server.sh start FOLDER   make a cluster in FOLDER/data and start it
#   scripts/pg_server.sh stop FOLDER    stop it (FOLDER stays; remove it yourself)
#
# The server listens on 127.0.0.1 only, on a free port, and on a Unix socket in FOLDER. Its
# superuser is 'postgres' with a random password kept in FOLDER/superuser_password (mode 600);
# connections over TCP need that password (scram-sha-256), those over the socket in FOLDER
# (readable by its owner only) are trusted. 'start' prints the port on its last line, never the
# password. PostgreSQL refuses to run as root: as root, the cluster belongs to the 'postgres'
# user that Debian's package creates. The binaries come from Debian's postgresql package
# (scripts/setup.sh installs it); PG_BIN overrides where they are.
set -euo pipefail

usage() { echo "usage: $0 start|stop FOLDER" >&2; exit 2; }
[ $# -eq 2 ] || usage
action=$1
folder=$(realpath -m "$2")

if [ -z "${PG_BIN:-}" ]; then
  PG_BIN=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
fi
if [ -z "$PG_BIN" ] || [ ! -x "$PG_BIN/pg_ctl" ]; then
  echo "pg_server: PostgreSQL server binaries not found (looked in /usr/lib/postgresql/*/bin); expected Debian's postgresql package (run scripts/setup.sh)" >&2
  exit 1
fi

as_owner() {
  if [ "$(id -u)" -eq 0 ]; then
    runuser -u postgres -- "$@"
  else
    "$@"
  fi
}

case "$action" in
  start)
    mkdir -p "$folder"
    chmod 700 "$folder"
    if [ "$(id -u)" -eq 0 ]; then
      if ! id postgres >/dev/null 2>&1; then
        echo "pg_server: running as root and there is no 'postgres' user; expected Debian's postgresql package (run scripts/setup.sh)" >&2
        exit 1
      fi
      chown postgres: "$folder"
      # the server (user postgres) must reach FOLDER: every folder above it must be searchable
      if ! runuser -u postgres -- test -w "$folder"; then
        echo "pg_server: $folder is not reachable for the user postgres; expected a folder under a world-searchable one such as /tmp" >&2
        exit 1
      fi
    fi
    password=$(head -c 24 /dev/urandom | base64 | tr -dc 'A-Za-z0-9')
    as_owner bash -c "umask 077 && printf '%s\n' '$password' > '$folder/superuser_password'"
    as_owner "$PG_BIN/initdb" -D "$folder/data" -U postgres --pwfile="$folder/superuser_password" \
      --auth-local=trust --auth-host=scram-sha-256 -E UTF8 --locale=C.UTF-8 >"$folder/initdb.log" 2>&1 \
      || { echo "pg_server: initdb failed; see $folder/initdb.log" >&2; exit 1; }
    # A free port: ask the kernel for one, then start; another process may take it in
    # between, so a failed start is tried again on a new port.
    for attempt in 1 2 3 4 5; do
      port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
      if as_owner "$PG_BIN/pg_ctl" -D "$folder/data" -l "$folder/server.log" -w -t 60 \
           -o "-c listen_addresses=127.0.0.1 -p $port -c unix_socket_directories='$folder' -c max_connections=100 -c fsync=off" \
           start >/dev/null 2>&1; then
        echo "$port" | as_owner tee "$folder/port" >/dev/null
        echo "$port"
        exit 0
      fi
      echo "pg_server: start on port $port failed (attempt $attempt); see $folder/server.log" >&2
    done
    exit 1
    ;;
  stop)
    if [ -f "$folder/data/postmaster.pid" ]; then
      as_owner "$PG_BIN/pg_ctl" -D "$folder/data" -m fast -w stop >/dev/null
    fi
    ;;
  *)
    usage
    ;;
esac
