#!/usr/bin/env bash
# A real, headless, local-only Label Studio for tests and demos, in a venv of its own (it pins
# packages that clash with ours).
#
#   scripts/labelstudio.sh install    # the venv, once: $SSTS_LS_HOME/venv (3-15 min on 2 cores)
#   scripts/labelstudio.sh template   # the migrated database each start copies, once (about 40 s)
#   scripts/labelstudio.sh start      # start in the background, return when /health answers
#   scripts/labelstudio.sh tokens     # "legacy <token>" and "pat <personal access token>"
#   scripts/labelstudio.sh stop       # stop the one that `start` started (by its PID)
#   scripts/labelstudio.sh env        # the environment below, as `export` lines
#
# Settings (environment):
#   SSTS_LS_HOME      where the venv lives (default ~/.cache/ssts-labelstudio)
#   SSTS_LS_DATA      Label Studio's data: database, media, PID, log, PAT (default $SSTS_LS_HOME/data)
#   SSTS_LS_PORT      port on 127.0.0.1 (default 18765; 0 picks a free one)
#   SSTS_LS_VERSION   the label-studio release from pip (default 1.23.2)
#   LABEL_STUDIO_USERNAME / LABEL_STUDIO_PASSWORD / LABEL_STUDIO_USER_TOKEN: the user made at start.
# `start` prints "url http://127.0.0.1:PORT".
set -euo pipefail

LS_HOME=${SSTS_LS_HOME:-$HOME/.cache/ssts-labelstudio}
LS_DATA=${SSTS_LS_DATA:-$LS_HOME/data}
LS_PORT=${SSTS_LS_PORT:-18765}
LS_VERSION=${SSTS_LS_VERSION:-1.23.2}
LS_BIN=$LS_HOME/venv/bin/label-studio

export LABEL_STUDIO_BASE_DATA_DIR=$LS_DATA
export DJANGO_DB=sqlite
export SENTRY_DSN= FRONTEND_SENTRY_DSN=          # the sentry-sdk that pip brings crashes 1.23.2 otherwise
export COLLECT_ANALYTICS=false
export LABEL_STUDIO_USERNAME=${LABEL_STUDIO_USERNAME:-admin@example.com}
export LABEL_STUDIO_PASSWORD=${LABEL_STUDIO_PASSWORD:-local-test-password}
# A legacy token made at start. New organisations have legacy tokens off and default to personal
# access tokens; this turns them on so that both kinds can be tested (and a PAT made with it).
export LABEL_STUDIO_USER_TOKEN=${LABEL_STUDIO_USER_TOKEN:-localtesttoken0123456789abcdef}
export LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN=true
export LABEL_STUDIO_DISABLE_SIGNUP_WITHOUT_LINK=true
export ML_BLOCK_LOCAL_IP=false                    # an ML backend on 127.0.0.1 may connect
export SSRF_PROTECTION_ENABLED=false              # and its webhook too
# Refuse invalid predictions on import instead of only logging them (as recent releases do).
export fflag_feat_utc_210_prediction_validation_15082025=true
export LOG_LEVEL=${LOG_LEVEL:-WARNING}
# Keep Label Studio's own files out of $HOME.
export XDG_CONFIG_HOME=$LS_DATA/xdg/config XDG_DATA_HOME=$LS_DATA/xdg/data XDG_CACHE_HOME=$LS_HOME/xdg/cache

url_file=$LS_DATA/url
pid_file=$LS_DATA/ls.pid
# A new database takes a minute of migrations: the first start keeps a copy of its database as
# it stands then (migrated, the user made, nothing else), and later starts on new data begin from it.
template=$LS_HOME/template-$LS_VERSION-$(echo "$LABEL_STUDIO_USERNAME:$LABEL_STUDIO_USER_TOKEN" | sha1sum | cut -c1-12).sqlite3

install() {
  [ -x "$LS_BIN" ] && "$LS_HOME/venv/bin/python" -c "import importlib.metadata as m; \
    assert m.version('label-studio') == '$LS_VERSION'" 2>/dev/null && return 0
  echo "labelstudio: installing label-studio $LS_VERSION into $LS_HOME/venv" >&2
  mkdir -p "$LS_HOME"
  [ -x "$LS_HOME/venv/bin/python" ] || python3 -m venv "$LS_HOME/venv"
  "$LS_HOME/venv/bin/python" -m pip install -q "label-studio==$LS_VERSION"
}

healthy() { curl -sf --max-time 2 "$1/health" >/dev/null 2>&1; }

start() {
  [ -x "$LS_BIN" ] || { echo "labelstudio: not installed; run: $0 install" >&2; exit 1; }
  mkdir -p "$LS_DATA"
  local db=$LS_DATA/label_studio.sqlite3 fresh=0
  if [ ! -s "$db" ]; then fresh=1; [ -s "$template" ] && cp "$template" "$db" && fresh=0; fi
  if [ -f "$pid_file" ] && kill -0 "$(cat "$pid_file")" 2>/dev/null && healthy "$(cat "$url_file")"; then
    echo "url $(cat "$url_file")"; return 0
  fi
  local port=$LS_PORT
  [ "$port" = 0 ] && port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  local url="http://127.0.0.1:$port"
  if healthy "$url"; then echo "labelstudio: something already answers at $url" >&2; exit 1; fi
  nohup "$LS_BIN" start --no-browser --internal-host 127.0.0.1 -p "$port" > "$LS_DATA/ls.log" 2>&1 &
  echo $! > "$pid_file"
  echo "$url" > "$url_file"
  # A first start migrates a new database: 30-80 s here.
  for _ in $(seq 1 600); do
    if healthy "$url"; then
      [ "$fresh" = 1 ] && python3 -c 'import sqlite3, sys; sqlite3.connect(sys.argv[1]).backup(sqlite3.connect(sys.argv[2]))' \
        "$db" "$template.new" && mv "$template.new" "$template"
      echo "url $url"; return 0
    fi
    kill -0 "$(cat "$pid_file")" 2>/dev/null || { echo "labelstudio: exited; see $LS_DATA/ls.log" >&2; tail -5 "$LS_DATA/ls.log" >&2; exit 1; }
    sleep 0.5
  done
  echo "labelstudio: no answer at $url in 300 s; see $LS_DATA/ls.log" >&2; exit 1
}

# Label Studio shows a PAT once, when it is made, and lets a user hold one: it is kept in $LS_DATA/pat.
tokens() {
  local url; url=$(cat "$url_file")
  echo "legacy $LABEL_STUDIO_USER_TOKEN"
  if [ ! -s "$LS_DATA/pat" ]; then
    curl -sf -X POST -H "Authorization: Token $LABEL_STUDIO_USER_TOKEN" "$url/api/token/" \
      | python3 -c 'import json, sys; print(json.load(sys.stdin)["token"])' > "$LS_DATA/pat.new" \
      || { echo "labelstudio: could not make a PAT (the user may hold one already: use a new SSTS_LS_DATA)" >&2; exit 1; }
    mv "$LS_DATA/pat.new" "$LS_DATA/pat"
  fi
  echo "pat $(cat "$LS_DATA/pat")"
}

# A start on a throwaway data folder: the migrations run once, and the database they leave
# becomes the template every later start copies (seconds instead of a minute of migrations).
template() {
  [ -s "$template" ] && return 0
  local scratch; scratch=$(mktemp -d)
  SSTS_LS_DATA=$scratch SSTS_LS_PORT=0 bash "$0" start >/dev/null
  SSTS_LS_DATA=$scratch bash "$0" stop
  rm -rf "$scratch"
  [ -s "$template" ] || { echo "labelstudio: the template database was not made" >&2; exit 1; }
}

stop() {
  [ -f "$pid_file" ] || return 0
  local pid; pid=$(cat "$pid_file")
  if kill "$pid" 2>/dev/null; then
    for _ in $(seq 1 40); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
    kill -9 "$pid" 2>/dev/null || true
  fi
  rm -f "$pid_file"
}

case "${1:-}" in
  install) install ;;
  template) template ;;
  start) start ;;
  tokens) tokens ;;
  stop) stop ;;
  env) export -p | grep -E ' (LABEL_STUDIO_|DJANGO_DB|SENTRY_DSN|FRONTEND_SENTRY_DSN|COLLECT_ANALYTICS|ML_BLOCK|SSRF|fflag_|XDG_)' ;;
  *) echo "usage: $0 install|template|start|tokens|stop|env" >&2; exit 2 ;;
esac
