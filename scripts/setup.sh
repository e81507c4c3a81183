#!/usr/bin/env bash
# Installs what istar-rs needs on a fresh Debian bookworm machine with rustup.
# Idempotent: safe to run again; skips what is already there.
# ISTAR_SKIP_WEB=1 skips the browser demo's tools (wasm32, wasm-bindgen, wasm-pack, chromium, npm).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }
apt_updated=0
apt_install() {
  if [ "$apt_updated" = 0 ]; then as_root apt-get update -qq; apt_updated=1; fi
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "$@"
}

# A C toolchain: rustc links through `cc`, and some dependencies' build scripts compile C.
command -v cc >/dev/null || apt_install build-essential

# The training loss plots (plotters' text through font-kit) link fontconfig and need a font.
pkg-config --exists fontconfig 2>/dev/null || apt_install pkg-config libfontconfig1-dev
[ -n "$(fc-list 2>/dev/null | head -1)" ] || apt_install fontconfig fonts-dejavu-core

# rustfmt and clippy: the test command checks formatting and lints before the tests.
for c in rustfmt clippy; do
  rustup component list --installed | grep -q "^$c" || rustup component add "$c"
done

# The bare no_std target the test suite builds `istar-core` for.
if ! rustup target list --installed | grep -qx thumbv7em-none-eabihf; then
  rustup target add thumbv7em-none-eabihf
fi

# SDU's ur_rtde (PyPI), the standard RTDE client library the virtual UR3 is tested against,
# in a virtual environment outside the clone.
VENV="${ISTAR_VENV:-$HOME/.cache/istar-venv}"
if ! "$VENV/bin/python" -c "import rtde_receive, rtde_io" 2>/dev/null; then
  command -v python3 >/dev/null || apt_install python3
  python3 -m venv --clear "$VENV" 2>/dev/null || { apt_install python3-venv; python3 -m venv --clear "$VENV"; }
  # Wheels exist for CPython 3.11 and 3.12 (manylinux x86_64); a source build would need boost.
  "$VENV/bin/pip" install --quiet --disable-pip-version-check --only-binary=:all: ur-rtde==1.6.5 || {
    echo "setup: no ur-rtde 1.6.5 wheel for $("$VENV/bin/python" --version); the ur_rtde interop test needs one (CPython 3.11 or 3.12)" >&2
    exit 1
  }
fi

[ "${ISTAR_SKIP_WEB:-0}" = 1 ] && exit 0

# --- The browser demo (web/, www/, tests/browser/) ---------------------------------------
# Tools that are not Debian packages or rustup targets go to one directory outside the
# clone, so that they survive a fresh checkout on the same machine.
TOOLS="${ISTAR_TOOLS:-$HOME/.cache/istar-tools}"
mkdir -p "$TOOLS"


# wasm32 for the web crate.
if ! rustup target list --installed | grep -qx wasm32-unknown-unknown; then
  rustup target add wasm32-unknown-unknown
fi

# wasm-bindgen-cli at exactly the wasm-bindgen version of web/Cargo.lock (about 6 min once):
# wasm-bindgen for the page's builds, wasm-bindgen-test-runner for web/tests (scripts/test.sh).
WB_VERSION="$(awk '/^name = "wasm-bindgen"$/ {getline; gsub(/version = |"/, ""); print; exit}' "$ROOT/web/Cargo.lock")"
if [ "$("$TOOLS/bin/wasm-bindgen" --version 2>/dev/null | awk '{print $2}')" != "$WB_VERSION" ] || \
   [ "$("$TOOLS/bin/wasm-bindgen-test-runner" --version 2>/dev/null | awk '{print $2}')" != "$WB_VERSION" ]; then
  # Not --locked: its own lockfile pins a webpki-roots version the registry does not serve.
  cargo install wasm-bindgen-cli --version "$WB_VERSION" --root "$TOOLS" --force
fi

# wasm-pack, which builds the widget's npm package (scripts/package-widget.sh; a few minutes once).
WP_VERSION=0.15.1
if [ "$("$TOOLS/bin/wasm-pack" --version 2>/dev/null | awk '{print $2}')" != "$WP_VERSION" ]; then
  cargo install wasm-pack --version "$WP_VERSION" --locked --root "$TOOLS" --force
fi

# Headless Chromium (its SwiftShader gives WebGPU without a GPU) and node for the tests.
command -v chromium >/dev/null || apt_install chromium
command -v node >/dev/null && command -v npm >/dev/null || apt_install nodejs npm

# three.js (the page's renderer), playwright-core (drives /usr/bin/chromium; it never
# downloads a browser) and binaryen 132 (wasm-opt for the served build), from the lock file.
if [ ! -f "$ROOT/www/node_modules/.package-lock.json" ] || \
   ! cmp -s "$ROOT/www/package-lock.json" "$ROOT/www/node_modules/.istar-lock"; then
  (cd "$ROOT/www" && PLAYWRIGHT_SKIP_BROWSER_DOWNLOAD=1 npm ci --no-audit --no-fund --loglevel=error)
  cp "$ROOT/www/package-lock.json" "$ROOT/www/node_modules/.istar-lock"
fi
