#!/usr/bin/env bash
# The main job: the browser demo. Installs what it needs, builds the wasm (web/ → www/pkg/,
# scripts/build-web.sh) and serves www/ on 127.0.0.1 with istar-serve (serve/: a small file
# server that compiles without the training stack), printing the URL; Ctrl-C stops it.
# `istar demo` does the same from the full command line.
#   ISTAR_DEMO_ADDR=127.0.0.1:8000   where to serve
#   ISTAR_DEMO_RELEASE=1             the optimised wasm (release + wasm-opt + gzip/brotli; ~30 min clean on 2 cores)
# Arguments: --release (as ISTAR_DEMO_RELEASE=1) and --no-build (serve what www/pkg/ holds), as
# `istar demo` takes them; the others go to istar-serve (e.g. --root DIR).
# The pictures of an expert episode that this command used to write: `istar sim render`.
set -euo pipefail
cd "$(dirname "$0")/.."
release="${ISTAR_DEMO_RELEASE:-0}" build=1 rest=()
for a in "$@"; do
  case "$a" in
    --release) release=1 ;;
    --no-build) build=0 ;;
    *) rest+=("$a") ;;
  esac
done
bash scripts/setup.sh
if [ "$build" = 1 ]; then
  if [ "$release" = 1 ]; then
    ISTAR_WEB_PROFILE=release ISTAR_WASM_OPT=1 bash scripts/build-web.sh
  else
    bash scripts/build-web.sh
  fi
fi
cargo run --release --locked -p istar-serve -- --addr "${ISTAR_DEMO_ADDR:-127.0.0.1:8000}" "${rest[@]}"
