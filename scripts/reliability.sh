#!/usr/bin/env bash
# The reliability figures of docs/results/reliability.md, regenerated: libFuzzer on every
# fuzz target (scripts/fuzz.sh), the UR3 soak on the shipped policy (`istar ur3 soak`) and the
# fault runs (`istar ur3 faults`), combined into docs/results/reliability.json.
#   ISTAR_BIN=PATH            the istar binary (default: the release build, built here)
#   ISTAR_SOAK_MINUTES=10     how long the soak runs
#   ISTAR_FUZZ_RUNS=1000000   inputs per fuzz target (ISTAR_FUZZ_SECONDS caps each, default 3600)
#   ISTAR_RELIABILITY_OUT=DIR where the parts are written (default /var/tmp/istar-runs/reliability)
#   ISTAR_SKIP=fuzz,soak,faults  parts not to run again (their files in the folder are used)
# Takes about an hour on two cores; the soak and the faults time real-time control loops, so
# run nothing else meanwhile (the fuzzer runs first, alone).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
cd "$ROOT"
OUT="${ISTAR_RELIABILITY_OUT:-/var/tmp/istar-runs/reliability}"
SKIP=",${ISTAR_SKIP:-},"
mkdir -p "$OUT"
if [ -z "${ISTAR_BIN:-}" ]; then
  cargo build --release --locked -p istar-core --bin istar
  ISTAR_BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/istar"
fi
if [[ "$SKIP" != *,fuzz,* ]]; then
  rm -f "$OUT/fuzz.jsonl"
  ISTAR_FUZZ_REPORT="$OUT/fuzz.jsonl" bash scripts/fuzz.sh
fi
if [[ "$SKIP" != *,soak,* ]]; then
  "$ISTAR_BIN" ur3 soak --minutes "${ISTAR_SOAK_MINUTES:-10}" --out "$OUT/soak.json"
fi
if [[ "$SKIP" != *,faults,* ]]; then
  "$ISTAR_BIN" ur3 faults --out "$OUT/faults.json"
fi
python3 - "$OUT" docs/results/reliability.json <<'PY'
import json, sys
out, dest = sys.argv[1], sys.argv[2]
fuzz = {}
for line in open(f"{out}/fuzz.jsonl"):
    r = json.loads(line)
    t = fuzz.setdefault(r["target"], {"target": r["target"], "inputs": 0, "seconds": 0, "crashes": 0, "sessions": []})
    t["inputs"] += r["inputs"]
    t["seconds"] += r["seconds"]
    t["crashes"] += r["result"] != "ok"
    t["sessions"].append(r)
doc = {
    "command": "bash scripts/reliability.sh",
    "fuzz": list(fuzz.values()),
    "soak": json.load(open(f"{out}/soak.json")),
    "faults": json.load(open(f"{out}/faults.json")),
}
json.dump(doc, open(dest, "w"), indent=1)
open(dest, "a").write("\n")
print(f"wrote {dest}")
PY
