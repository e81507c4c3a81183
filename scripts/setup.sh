#!/usr/bin/env bash
# Installs what istar-rs needs on a fresh Debian bookworm machine with rustup.
# Idempotent: safe to run again; skips what is already there.
set -euo pipefail

# The bare no_std target the test suite builds `istar-core` for.
if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
  rustup target add thumbv7em-none-eabihf
fi
