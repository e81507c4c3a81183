#!/usr/bin/env bash
# Installs what istar-rs needs on a fresh Debian bookworm machine with rustup.
# Idempotent: safe to run again; skips what is already there.
set -euo pipefail

# The bare no_std target the test suite builds `istar-core` for.
if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
  rustup target add thumbv7em-none-eabihf
fi

# A Python with SDU's ur_rtde (a standard RTDE client, from PyPI) for the test that drives
# the virtual UR3 with it. A venv of our own: Debian's system Python refuses pip installs.
ISTAR_VENV="${ISTAR_VENV:-$HOME/.cache/istar-venv}"
if ! "$ISTAR_VENV/bin/python" -c "import rtde_receive, rtde_io" 2>/dev/null; then
  if ! python3 -m venv --help >/dev/null 2>&1 || ! python3 -c "import ensurepip" 2>/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
      apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv
    else
      echo "setup: python3-venv is missing (sudo apt-get install python3-venv)" >&2
      exit 1
    fi
  fi
  rm -rf "$ISTAR_VENV"
  python3 -m venv "$ISTAR_VENV"
  "$ISTAR_VENV/bin/python" -m pip install --quiet --disable-pip-version-check "ur-rtde==1.6.5"
fi
