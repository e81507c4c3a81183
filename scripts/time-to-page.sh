#!/usr/bin/env bash
# The time from a fresh clone to a playable page, as a visitor of the README would spend it:
# clones this repository's HEAD into a new folder, runs `bash scripts/demo.sh` there with an
# empty cargo target directory (the tools of scripts/setup.sh and the downloaded crates are
# reused: what a second clone on the same machine costs), waits until the page is served, opens
# it in headless Chromium and waits for an iSTAR policy query to answer in it. Writes the
# figures as JSON (default out/time-to-page.json), which `node tests/browser/bench.mjs
# --fresh-clone FILE` puts into docs/results/web.json.
#   bash scripts/time-to-page.sh [OUT.json]
# Takes both cores for about 8 minutes: pause other work first for a figure worth comparing.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
OUT="${1:-$ROOT/out/time-to-page.json}"
mkdir -p "$(dirname "$OUT")"
OUT="$(cd "$(dirname "$OUT")" && pwd)/$(basename "$OUT")"
work="$(mktemp -d /tmp/istar-fresh-XXXXXX)"
port="${ISTAR_FRESH_PORT:-8765}"
demo=""
cleanup() {
  [ -n "$demo" ] && kill -- "-$demo" 2>/dev/null || true
  rm -rf "$work"
}
trap cleanup EXIT

git clone -q "$ROOT" "$work/clone"
commit="$(git -C "$work/clone" rev-parse --short HEAD)"
t0=$(date +%s.%N)
# A process group of its own, so that the build behind the page stops with it.
setsid env CARGO_TARGET_DIR="$work/target" ISTAR_DEMO_ADDR="127.0.0.1:$port" \
  bash "$work/clone/scripts/demo.sh" > "$work/demo.log" 2>&1 &
demo=$!
until grep -q "http://127.0.0.1:$port/" "$work/demo.log"; do
  kill -0 "$demo" 2>/dev/null || { tail -30 "$work/demo.log" >&2; echo "time-to-page.sh: demo.sh stopped before it served" >&2; exit 1; }
  sleep 2
done
t_served=$(date +%s.%N)
cpu_build=$(grep -m1 -o 'Finished `release` profile .* in [0-9a-z. ]*' "$work/demo.log" || true)
# The page, as a visitor opens it: ready, then one policy query of the first view (iSTAR).
node "$ROOT/tests/browser/first-query.mjs" "http://127.0.0.1:$port/index.html" > "$work/page.json"
t_query=$(date +%s.%N)
node -e '
const fs = require("fs");
const [out, commit, t0, served, query, page, cpu] = process.argv.slice(1);
const p = JSON.parse(fs.readFileSync(page, "utf8"));
const r = { command: "bash scripts/time-to-page.sh", commit, measured_at: new Date().toISOString(),
  seconds_to_served: +(served - t0).toFixed(1), seconds_to_first_query: +(query - t0).toFixed(1),
  cpu_only_wasm_build: cpu || null, page: p,
  note: "fresh clone, empty cargo target directory, setup.sh tools and crates already on the machine" };
fs.writeFileSync(out, JSON.stringify(r, null, 2) + "\n");
console.log(`served ${r.seconds_to_served} s after demo.sh started; first iSTAR query answered at ${r.seconds_to_first_query} s (${out})`);
' "$OUT" "$commit" "$t0" "$t_served" "$t_query" "$work/page.json" "$cpu_build"
