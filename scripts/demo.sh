#!/usr/bin/env bash
# The main job: the browser demo. Installs what it needs, builds the CPU-only wasm in release
# (web/ → www/pkg-cpu/, scripts/build-web.sh: what visitors download first, 1.0 MB brotli),
# serves www/ on 127.0.0.1 with istar-serve (serve/: a small file server that compiles without
# the training stack), printing the URL, and builds the WebGPU wasm (www/pkg/, dev profile)
# behind it; Ctrl-C stops both.
# `istar demo` does the same from the full command line.
#   ISTAR_DEMO_ADDR=127.0.0.1:8000   where to serve
#   ISTAR_DEMO_RELEASE=1             both builds optimised (release + wasm-opt + gzip/brotli; ~30 min clean on 2 cores)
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
behind=""
if [ "$build" = 1 ]; then
  if [ "$release" = 1 ]; then
    ISTAR_WEB_FEATURES=cpu ISTAR_WEB_PROFILE=release ISTAR_WASM_OPT=1 bash scripts/build-web.sh
    ISTAR_WEB_PROFILE=release ISTAR_WASM_OPT=1 bash scripts/build-web.sh
  else
    # What the page needs first: the CPU-only wasm (www/pkg-cpu/, the page's choice wherever
    # WebGPU is missing or a software renderer), in release: 1.0 MB over the wire instead of
    # the dev build's 1.9. The WebGPU build (www/pkg/) follows while the page is served; until
    # it is there, the page runs on the CPU and says so.
    ISTAR_WEB_FEATURES=cpu ISTAR_WEB_PROFILE=release bash scripts/build-web.sh
    mkdir -p out
    echo "building the WebGPU wasm behind the served page (log: out/webgpu-build.log)" >&2
    bash scripts/build-web.sh > out/webgpu-build.log 2>&1 &
    behind=$!
  fi
fi
# Ctrl-C stops the build behind the page too.
[ -n "$behind" ] && trap 'kill "$behind" 2>/dev/null || true' EXIT
cargo run --release --locked -p istar-serve -- --addr "${ISTAR_DEMO_ADDR:-127.0.0.1:8000}" "${rest[@]}"
