#!/usr/bin/env bash
# The <istar-demo> widget as an npm package: `wasm-pack build web --target web` (the wasm, its
# JS and .d.ts, package.json), then the element and its modules from www/, three.js (vendored
# into three/, so that no bundler or import map is needed) and the shipped weights beside them.
#   bash scripts/package-widget.sh [OUT]      (default out/npm), then: cd OUT && npm pack
# Options (environment), as scripts/build-web.sh's:
#   ISTAR_WEB_PROFILE=release|dev   release (default: lto, ~25 min clean) or dev (the tests' build)
#   ISTAR_WEB_FEATURES=webgpu|cpu   webgpu (default: WebGPU + CPU fallback) or cpu (CPU only, small)
# Needs `bash scripts/setup.sh` first (wasm-pack, wasm-bindgen-cli, the npm packages in www/).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
TOOLS="${ISTAR_TOOLS:-$HOME/.cache/istar-tools}"
PROFILE="${ISTAR_WEB_PROFILE:-release}"
FEATURES="${ISTAR_WEB_FEATURES:-webgpu}"
OUT="${1:-$ROOT/out/npm}"
# OUT is emptied first: it must be new, empty, or an earlier package of this script.
if [ -e "$OUT" ] && [ -n "$(ls -A "$OUT")" ] && ! grep -qs '"name": "istar-web"' "$OUT/package.json"; then
  echo "package-widget.sh: $OUT holds other files; give a new or empty folder" >&2
  exit 2
fi
OUT="$(mkdir -p "$OUT" && cd "$OUT" && pwd)"
# build-web.sh's target directory: a package of the tests' build reuses what it compiled.
TARGET_DIR="${ISTAR_WEB_TARGET_DIR:-${CARGO_TARGET_DIR:-$ROOT/target}/web}"

for tool in wasm-pack wasm-bindgen; do
  [ -x "$TOOLS/bin/$tool" ] || { echo "$tool is missing at $TOOLS/bin/$tool: run bash scripts/setup.sh" >&2; exit 1; }
done
three="$ROOT/www/node_modules/three"
[ -f "$three/build/three.module.js" ] || { echo "three.js is missing in www/node_modules: run bash scripts/setup.sh" >&2; exit 1; }
compgen -G "$ROOT/weights/*.istar" >/dev/null || { echo "no shipped weights in weights/" >&2; exit 1; }

case "$PROFILE" in release) mode=--release ;; dev) mode=--dev ;; *) echo "ISTAR_WEB_PROFILE must be release or dev, not '$PROFILE'" >&2; exit 2 ;; esac
cargo_args=(--locked)
case "$FEATURES" in webgpu) ;; cpu) cargo_args+=(--no-default-features) ;; *) echo "ISTAR_WEB_FEATURES must be webgpu or cpu, not '$FEATURES'" >&2; exit 2 ;; esac

rm -rf "${OUT:?}"
echo "wasm-pack build web ($PROFILE, $FEATURES) into $OUT" >&2
# --mode no-install: wasm-pack takes the wasm-bindgen on PATH (setup.sh's, at web/Cargo.lock's
# version) instead of downloading one.
PATH="$TOOLS/bin:$PATH" CARGO_TARGET_DIR="$TARGET_DIR" \
  "$TOOLS/bin/wasm-pack" --log-level error build "$ROOT/web" --target web "$mode" --mode no-install \
  --out-dir "$OUT" --out-name istar_web -- "${cargo_args[@]}"
# wasm-pack's .gitignore would keep the folder out of a repository the package is copied into.
rm -f "$OUT/.gitignore"

cp "$ROOT"/www/{istar-demo.js,istar-demo.d.ts,runtime.js,worker.js,player.js,panels.js,view.js} "$OUT/"
mkdir -p "$OUT/three" "$OUT/weights"
cp "$three"/build/three.module.js "$three"/build/three.core.js "$three"/LICENSE "$OUT/three/"
cp "$ROOT"/weights/*.istar "$OUT/weights/"

# The two lines that differ from the page's layout; each must match exactly once.
rewrite() { # rewrite FILE FROM TO
  local n
  n=$(grep -cF -- "$2" "$1" || true)
  [ "$n" = 1 ] || { echo "package-widget.sh: expected one line '$2' in $1, found $n" >&2; exit 1; }
  FROM="$2" TO="$3" perl -0pi -e 's/\Q$ENV{FROM}\E/$ENV{TO}/' "$1"
}
rewrite "$OUT/view.js" "from './node_modules/three/build/three.module.js';" "from './three/three.module.js';"
rewrite "$OUT/runtime.js" "const PACKAGED = false;" "const PACKAGED = true;"

# package.json: the crate's name, version, description and licence, the element as the entry.
node - "$ROOT/web/Cargo.toml" "$OUT" <<'EOF'
const fs = require('fs'), path = require('path');
const [toml, out] = process.argv.slice(2);
const field = (k) => (fs.readFileSync(toml, 'utf8').match(new RegExp(`^${k} = "([^"]*)"`, 'm')) ?? [])[1];
const file = path.join(out, 'package.json');
const base = fs.existsSync(file) ? JSON.parse(fs.readFileSync(file, 'utf8')) : {};
const files = [...new Set([...(base.files ?? []), 'istar_web.js', 'istar_web.d.ts', 'istar_web_bg.wasm', 'istar_web_bg.wasm.d.ts',
  'istar-demo.js', 'istar-demo.d.ts', 'runtime.js', 'worker.js', 'player.js', 'panels.js', 'view.js', 'three/', 'weights/', 'README.md'])];
for (const f of files) if (!fs.existsSync(path.join(out, f))) throw new Error(`package-widget.sh: ${f} is missing in ${out}`);
const pkg = {
  name: base.name ?? field('name'), version: base.version ?? field('version'),
  description: 'The <istar-demo> widget: iSTAR (a structured vision-language-action policy) and its UR3 tabletop simulator, in the browser on WebGPU with a CPU fallback',
  license: base.license ?? field('license'), type: 'module', files,
  main: 'istar-demo.js', module: 'istar-demo.js', types: 'istar-demo.d.ts',
  exports: { '.': { types: './istar-demo.d.ts', default: './istar-demo.js' }, './runtime.js': './runtime.js',
    './wasm': { types: './istar_web.d.ts', default: './istar_web.js' }, './weights/*': './weights/*', './package.json': './package.json' },
  sideEffects: ['./istar-demo.js'],
};
fs.writeFileSync(file, JSON.stringify(pkg, null, 2) + '\n');
EOF
echo "package: $OUT ($(du -sh "$OUT" | cut -f1)); cd $OUT && npm pack" >&2
