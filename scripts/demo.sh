#!/usr/bin/env bash
# The main job: runs a seeded episode of the lid-closed Place task with the scripted
# expert and writes pictures of it (scene views before and after, and a frame strip).
# Until the browser demo lands (issue 6), this is the demo.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo run --release --locked -p istar-core --bin istar -- sim render \
  --variant "${ISTAR_VARIANT:-place-lid-closed}" --seed "${ISTAR_SEED:-0}" --out "${ISTAR_OUT:-out/demo}" "$@"
