#!/usr/bin/env bash
# Builds the browser crate (web/) for wasm32 and puts the page's module in www/pkg/:
#   www/pkg/istar_web.js, istar_web_bg.wasm   (wasm-bindgen --target web)
#   www/weights/*.istar                       (the shipped weights, copied from weights/)
#   www/results/realworld.json                (their report, copied from docs/results/)
# Options (environment):
#   ISTAR_WEB_PROFILE=dev|release   dev (default: the tests' build, 5-7 min clean) or release (lto, ~25 min clean)
#   ISTAR_WEB_FEATURES=webgpu|cpu   webgpu (default: WebGPU + CPU fallback) or cpu (CPU only, small;
#                                   goes to www/pkg-cpu/, which browsers without WebGPU load instead)
#   ISTAR_WASM_OPT=1                also run wasm-opt -O (binaryen 132 from npm; minutes), gzip -9 and brotli -q 11
#   ISTAR_WEB_OUT=DIR               output folder (default www/pkg)
# Needs `bash scripts/setup.sh` first (wasm32 target, wasm-bindgen-cli, npm packages).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
TOOLS="${ISTAR_TOOLS:-$HOME/.cache/istar-tools}"
PROFILE="${ISTAR_WEB_PROFILE:-dev}"
FEATURES="${ISTAR_WEB_FEATURES:-webgpu}"
if [ "$FEATURES" = cpu ]; then OUT="${ISTAR_WEB_OUT:-$ROOT/www/pkg-cpu}"; else OUT="${ISTAR_WEB_OUT:-$ROOT/www/pkg}"; fi
# A target directory of its own: a build inside `cargo test` must not wait on the test's lock.
TARGET_DIR="${ISTAR_WEB_TARGET_DIR:-${CARGO_TARGET_DIR:-$ROOT/target}/web}"

args=(build --manifest-path "$ROOT/web/Cargo.toml" --target wasm32-unknown-unknown --locked)
[ "$PROFILE" = release ] && args+=(--release)
case "$FEATURES" in
  webgpu) ;;
  cpu) args+=(--no-default-features) ;;
  *) echo "ISTAR_WEB_FEATURES must be webgpu or cpu, not '$FEATURES'" >&2; exit 2 ;;
esac
dir=debug; [ "$PROFILE" = release ] && dir=release

echo "building web/ ($PROFILE, $FEATURES) in $TARGET_DIR" >&2
CARGO_TARGET_DIR="$TARGET_DIR" cargo "${args[@]}"
WASM="$TARGET_DIR/wasm32-unknown-unknown/$dir/istar_web.wasm"

WB="$TOOLS/bin/wasm-bindgen"
[ -x "$WB" ] || { echo "wasm-bindgen is missing at $WB: run bash scripts/setup.sh" >&2; exit 1; }
mkdir -p "$OUT"
bindgen=(--target web --out-dir "$OUT" --out-name istar_web)
[ "$PROFILE" = release ] && bindgen+=(--remove-name-section)
"$WB" "${bindgen[@]}" "$WASM"

# brotli FILE...: FILE.br (quality 11, node's zlib) beside each, which istar-serve answers to
# browsers that accept it (all current ones), before the gzip copy.
brotli() {
  node -e 'const z = require("zlib"), fs = require("fs");
    for (const f of process.argv.slice(1)) { const b = fs.readFileSync(f);
      fs.writeFileSync(f + ".br", z.brotliCompressSync(b, { params: { [z.constants.BROTLI_PARAM_QUALITY]: 11,
        [z.constants.BROTLI_PARAM_LGWIN]: 24, [z.constants.BROTLI_PARAM_SIZE_HINT]: b.length } })); }' "$@"
}

if [ "${ISTAR_WASM_OPT:-0}" = 1 ]; then
  # Debian's binaryen 108 breaks this module; binaryen 132 (npm) works. See TOOLCHAIN.md.
  node "$ROOT/www/node_modules/binaryen/bin/wasm-opt" -O --enable-bulk-memory --enable-nontrapping-float-to-int \
    --enable-sign-ext --enable-mutable-globals --enable-reference-types --enable-multivalue \
    "$OUT/istar_web_bg.wasm" -o "$OUT/istar_web_bg.opt.wasm"
  mv "$OUT/istar_web_bg.opt.wasm" "$OUT/istar_web_bg.wasm"
fi
if [ "${ISTAR_WASM_OPT:-0}" = 1 ] || [ "$PROFILE" = release ]; then
  # A release (or wasm-opt) build is what visitors download: gzip and brotli copies (the
  # CPU-only one: 4.9 MB raw, 1.4 MB gzip, 1.0 MB brotli).
  gzip -9 -k -f "$OUT/istar_web_bg.wasm"
  brotli "$OUT/istar_web_bg.wasm"
  ls -l "$OUT"/istar_web_bg.wasm* >&2
else
  # A gzip copy (seconds) for istar-serve to answer browsers that accept it: 7.7 MB of the dev
  # CPU-only wasm go over the wire as 1.9 MB.
  rm -f "$OUT/istar_web_bg.wasm.br"
  gzip -6 -k -f "$OUT/istar_web_bg.wasm"
fi

mkdir -p "$ROOT/www/weights"
# fresh FILE: gzip and brotli copies of FILE unless both are newer than it (minutes of brotli
# for the weights, which change rarely).
fresh() {
  [ "$1.gz" -nt "$1" ] || gzip -9 -c "$1" > "$1.gz"
  [ "$1.br" -nt "$1" ] || brotli "$1"
}
# The shipped weights, copied where they changed (a file gone from weights/ goes here too).
for f in "$ROOT"/www/weights/*.istar; do
  [ -e "$f" ] && [ ! -e "$ROOT/weights/$(basename "$f")" ] && rm -f "$f" "$f.gz" "$f.br"
done
for f in "$ROOT"/weights/*.istar; do
  [ -e "$f" ] || continue
  dest="$ROOT/www/weights/$(basename "$f")"
  cmp -s "$f" "$dest" || { cp -f "$f" "$dest"; rm -f "$dest.gz" "$dest.br"; }
  # Weights gain 3-13% from compression; three.js, which every page loads, 75-85%.
  fresh "$dest"
done
for f in "$ROOT"/www/node_modules/three/build/three.module.js "$ROOT"/www/node_modules/three/build/three.core.js; do
  [ -f "$f" ] && fresh "$f"
done
# The page's measured figures per task: the test episodes of the shipped weights, which are the
# seed-0 runs (docs/results/realworld-runs/<method>-s0.json; the report pools every seed), their
# success per variant only (the records, every episode of them, are 0.2 MB each).
mkdir -p "$ROOT/www/results"
node -e '
const fs = require("fs");
const [out, ...records] = process.argv.slice(1);
const docs = records.filter((f) => fs.existsSync(f)).map((f) => JSON.parse(fs.readFileSync(f, "utf8")));
const slim = { command: "bash scripts/realworld.sh report", seed_range: docs[0]?.seed_range, runs: "the shipped weights (seed 0 of each method)",
  reports: docs.flatMap((r) => r.reports.map((x) => ({ label: x.label, method: x.method, success: x.success }))) };
fs.writeFileSync(out, JSON.stringify(slim));
' "$ROOT/www/results/realworld.json" "$ROOT"/docs/results/realworld-runs/{istar,goal,subs}-s0.json
ls -l "$OUT/istar_web_bg.wasm" >&2
