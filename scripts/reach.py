#!/usr/bin/env python3
"""How well trained weights reach: the first query's translation against the expert's.

At an episode's first query the tool is at home and the expert's chunk reaches towards the
object the prompt names, so the error of the policy's chunk there says whether the policy
knows where that object is (`istar trace` per validation seed). Prints, per weight file, the
mean absolute error along x and y (cm) and the x motions of policy and expert.

    python3 scripts/reach.py [--istar BIN] [--variant place-lid-open] [--seed 500000]
                             [--episodes 12] WEIGHTS...
"""
import argparse
import json
import subprocess
import sys


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--istar", default="/var/tmp/istar-ci-target/release/istar")
    ap.add_argument("--variant", default="place-lid-open")
    ap.add_argument("--seed", type=int, default=500_000, help="first seed (validation seeds start at 500,000)")
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("weights", nargs="+")
    a = ap.parse_args()
    if a.seed < 500_000 or a.seed >= 1_000_000:
        sys.exit("error: use validation seeds (500,000 to 999,999): choices are made there, not on test seeds")
    print(f"{a.variant}, validation seeds {a.seed}..{a.seed + a.episodes - 1}: first query, policy against expert")
    print("| weights | mean abs error x (cm) | mean abs error y (cm) | policy x (cm) | expert x (cm) |")
    print("|---|---|---|---|---|")
    for w in a.weights:
        px, ex, dx, dy = [], [], [], []
        for s in range(a.seed, a.seed + a.episodes):
            out = subprocess.run([a.istar, "trace", "--weights", w, "--variant", a.variant, "--seed", str(s), "--json"],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                sys.exit(f"error: istar trace failed on {w} seed {s}: {out.stderr.strip()}")
            row = json.loads(out.stdout)["rows"][0]
            if row["policy"] is None:
                sys.exit(f"error: {w} seed {s}: the policy failed: {row['error']}")
            p, e = row["policy"]["translation"], row["expert"]["translation"]
            px.append(100 * p[0]); ex.append(100 * e[0])
            dx.append(abs(p[0] - e[0]) * 100); dy.append(abs(p[1] - e[1]) * 100)
        fmt = lambda xs: " ".join(f"{x:+.1f}" for x in xs)
        print(f"| {w} | {sum(dx) / len(dx):.1f} | {sum(dy) / len(dy):.1f} | {fmt(px)} | {fmt(ex)} |")


if __name__ == "__main__":
    main()
