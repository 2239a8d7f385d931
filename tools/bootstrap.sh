#!/usr/bin/env bash
# Set up what `make report` and `make test` need: the system library open3d links against,
# then .venv with every package pinned in requirements.lock, then this package (editable).
# Idempotent: the Makefile only runs it when the lock or pyproject.toml changed.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3.11}
command -v "$PYTHON" >/dev/null 2>&1 || PYTHON=python3
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  echo "bootstrap: error: Python 3.11 is required (found $("$PYTHON" --version 2>&1)); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi

# open3d's wheel links libusb-1.0, which a bare Debian/Ubuntu lacks.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1\.0\.so\.0'; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing libusb-1.0-0 (needed by open3d) with apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq libusb-1.0-0 >/dev/null
  else
    echo "bootstrap: error: open3d needs libusb-1.0; install it, then rerun:  sudo apt-get install -y libusb-1.0-0" >&2
    exit 1
  fi
fi

if [ ! -x .venv/bin/python ]; then
  echo "bootstrap: creating .venv with $("$PYTHON" --version)"
  "$PYTHON" -m venv .venv
fi
# uv (pinned) installs the lock: it unpacks the wheels in parallel and byte-compiles on every core,
# ~40 s where pip took ~105 s on 2 cores (fresh venv, cold caches); tools/pip_to_uv.py hands it
# pip's configuration (mirrors, local wheels, constraints), which uv does not read. Where uv
# cannot be had (or MARINESNOW_PIP=1), pip installs the lock as before: with --no-compile, then
# compileall on every core (pip compiles one file at a time, ~50 s of its set-up). compileall
# exits 1 for the few files in the wheels that are not Python 3.11 (torch's py312 test
# helpers), which pip and uv skip the same way, so its status is not the set-up's.
UV_VERSION=0.13.15
installed=
if [ "${MARINESNOW_PIP:-0}" != 1 ] \
   && .venv/bin/python -m pip install -q --disable-pip-version-check "uv==$UV_VERSION" >/dev/null 2>&1 \
   && uv_out=$(.venv/bin/python tools/pip_to_uv.py); then
  uv_flags=()
  [ -z "$uv_out" ] || mapfile -t uv_flags <<< "$uv_out"
  if .venv/bin/uv pip install -q --python .venv/bin/python --compile-bytecode "${uv_flags[@]}" -r requirements.lock; then
    installed=uv
  else
    echo "bootstrap: uv could not install requirements.lock; trying pip" >&2
  fi
fi
if [ -z "$installed" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-compile -r requirements.lock
  .venv/bin/python -m compileall -q -j 0 "$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_path("purelib"))')" \
    >/dev/null 2>&1 || true
  installed=pip
fi
.venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --no-build-isolation -e .
touch .venv/.installed
echo "bootstrap: .venv ready (the lock installed with $installed)"
