#!/usr/bin/env bash
# Sets up everything SSTS needs on a fresh Debian machine: system libraries for
# headless rendering and video, a virtual environment in .venv, the project and
# its development tools. Safe to run again; it only installs what is missing.
# `--test` (what `make test` runs) adds what only the tests use: a real Label Studio and a browser.
set -euo pipefail
cd "$(dirname "$0")/.."
FOR_TESTS=0
[ "${1:-}" = "--test" ] && FOR_TESTS=1

# Headless OpenGL (EGL on Mesa's llvmpipe) for the pyrender backend; ffmpeg libs come with PyAV.
# pydensecrf2 (the dense CRF) has no wheel: pip builds it from source, with g++ and Python's headers.
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libglib2.0-0 g++ python3-dev)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing system packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null || PYTHON=python3
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $PYTHON"
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.ssts-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --upgrade pip
  # torch is pinned to the small CPU build (a looser spec pulls a multi-GB CUDA build).
  .venv/bin/python -m pip install -q "torch==2.13.0"
  .venv/bin/python -m pip install -q -e ".[dev]"
  touch "$stamp"
fi

# Tests only (--test): datumaro, the dataset library CVAT's importers are built on, reads our
# exports back (tests/server/exports/test_datumaro.py). Its own venv: its pins conflict with
# the project's, and it takes about 5 minutes to install.
DATUMARO_VERSION=1.13.12
if [ "$FOR_TESTS" = 1 ] && ! .venv-datumaro/bin/python -c \
    "import datumaro, sys; sys.exit(datumaro.__version__ != '$DATUMARO_VERSION')" 2>/dev/null; then
  echo "setup: installing datumaro $DATUMARO_VERSION in .venv-datumaro (tests only)"
  [ -x .venv-datumaro/bin/python ] || "$PYTHON" -m venv .venv-datumaro
  .venv-datumaro/bin/python -m pip install -q "datumaro==$DATUMARO_VERSION"
fi

# Tests only (--test): a real Label Studio in a venv of its own under ~/.cache/ssts-labelstudio
# (scripts/labelstudio.sh; 3-15 minutes the first time), and Debian's chromium, which the tests
# drive with Playwright from the [dev] extra (Playwright's own browser download is never used).
if [ "$FOR_TESTS" = 1 ]; then
  if ! command -v chromium >/dev/null; then
    SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    echo "setup: installing chromium (tests only)"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends chromium
  fi
  bash scripts/labelstudio.sh install
  bash scripts/labelstudio.sh template  # its migrations, once: each test session's start copies them
fi
