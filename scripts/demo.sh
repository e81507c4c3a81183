#!/usr/bin/env bash
# The main job: the browser demo. Installs what it needs, builds the wasm (web/ → www/pkg/)
# and serves www/ on 127.0.0.1, printing the URL (`istar demo`; Ctrl-C stops it).
#   ISTAR_DEMO_ADDR=127.0.0.1:8000   where to serve
#   ISTAR_DEMO_RELEASE=1             the optimised wasm (release + wasm-opt + gzip/brotli; ~30 min clean on 2 cores)
# Extra arguments go to `istar demo` (e.g. --no-build).
# The pictures of an expert episode that this command used to write: `istar sim render`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
args=(--addr "${ISTAR_DEMO_ADDR:-127.0.0.1:8000}")
[ "${ISTAR_DEMO_RELEASE:-0}" = 1 ] && args+=(--release)
cargo run --release --locked -p istar-core --bin istar -- demo "${args[@]}" "$@"
