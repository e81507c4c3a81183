#!/usr/bin/env python3
"""Paired comparison of two rows of one `istar eval` report: the same seeds played by both, so
each episode is a pair (did A solve it, did B). Prints, and writes as markdown + JSON, per pair
of rows: both solved, only A, only B, neither; the difference in success with a 95% interval
(or the --level asked for) for paired proportions (Newcombe's method 10, from the Wilson
intervals of each rate); and the exact two-sided McNemar test on the discordant pairs. A
difference is called only where the interval excludes 0. `--also` pools the same rows of
further reports, played on other seeds (an episode played twice is refused).

    python3 scripts/paired.py REPORT.json A:B [A:B ...] [--also MORE.json ...] [--level 0.975] --out docs/results/NAME

e.g. `istar=f16 rows` against `istar[int8]`: `python3 scripts/paired.py docs/results/int8-check.json
istar:istar[int8] goal:goal[int8] --out docs/results/int8-paired`.
"""
import argparse
import json
import math
import sys

from stats import Z95, wilson, z_of


def newcombe_paired(both, only_a, only_b, neither, z=Z95):
    """Interval (at the normal quantile z) of p_A - p_B for paired proportions (Newcombe 1998, method 10)."""
    n = both + only_a + only_b + neither
    a, b = both + only_a, both + only_b
    pa, pb = a / n, b / n
    la, ua = wilson(a, n, z)
    lb, ub = wilson(b, n, z)
    d = pa - pb
    denom = (both + only_a) * (neither + only_b) * (both + only_b) * (neither + only_a)
    if denom == 0:
        phi = 0.0
    else:
        num = both * neither - only_a * only_b
        # Newcombe's continuity-free phi, with the correction he gives for num > 0 omitted.
        phi = num / math.sqrt(denom)
    dl = math.sqrt(max(0.0, (pa - la) ** 2 - 2 * phi * (pa - la) * (ub - pb) + (ub - pb) ** 2))
    du = math.sqrt(max(0.0, (ua - pa) ** 2 - 2 * phi * (ua - pa) * (pb - lb) + (pb - lb) ** 2))
    return d, d - dl, d + du


def mcnemar_exact(only_a, only_b):
    """Two-sided exact p-value: the discordant pairs against Binomial(n, 1/2)."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    k = min(only_a, only_b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def episodes_of(reports, label):
    out = {}
    for name, report in reports:
        rows = [e for e in report["episodes"] if e["label"] == label]
        if not rows:
            labels = sorted({e["label"] for e in report["episodes"]})
            sys.exit(f"paired.py: no row '{label}' in {name} (rows: {', '.join(labels)})")
        for run_i, run in enumerate(rows[0]["runs"]):
            for ep in run:
                key = (run_i, ep["variant"], ep["seed"])
                if key in out:
                    sys.exit(f"paired.py: row '{label}' played {ep['variant']} seed {ep['seed']} in more than one report")
                out[key] = bool(ep["success"])
    return out


def compare(reports, a, b, z=Z95):
    ea, eb = episodes_of(reports, a), episodes_of(reports, b)
    if ea.keys() != eb.keys():
        sys.exit(f"paired.py: rows '{a}' and '{b}' did not play the same episodes")
    counts = {"both": 0, "only_a": 0, "only_b": 0, "neither": 0}
    per_variant = {}
    for key in sorted(ea):
        sa, sb = ea[key], eb[key]
        k = "both" if sa and sb else "only_a" if sa else "only_b" if sb else "neither"
        counts[k] += 1
        v = per_variant.setdefault(key[1], {"both": 0, "only_a": 0, "only_b": 0, "neither": 0})
        v[k] += 1
    n = sum(counts.values())
    d, lo, hi = newcombe_paired(counts["both"], counts["only_a"], counts["only_b"], counts["neither"], z)
    return {
        "a": a, "b": b, "episodes": n, **counts,
        "success_a": (counts["both"] + counts["only_a"]) / n, "success_b": (counts["both"] + counts["only_b"]) / n,
        "difference": d, "difference_lo": lo, "difference_hi": hi,
        "mcnemar_p": mcnemar_exact(counts["only_a"], counts["only_b"]),
        "called": "A ahead" if lo > 0 else "B ahead" if hi < 0 else "not separated",
        "per_variant": per_variant,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("report", help="the JSON that `istar eval --report` wrote")
    ap.add_argument("pairs", nargs="+", help="A:B, two row labels of the report")
    ap.add_argument("--also", action="append", default=[], metavar="REPORT", help="pool the same rows of this report too (other seeds)")
    ap.add_argument("--level", type=float, default=0.95, help="the intervals' confidence level (default 0.95)")
    ap.add_argument("--out", help="write OUT.md and OUT.json")
    args = ap.parse_args()
    if not 0 < args.level < 1:
        sys.exit(f"paired.py: --level {args.level} is not between 0 and 1")
    z = z_of(args.level)
    reports = []
    for name in [args.report, *args.also]:
        with open(name) as f:
            reports.append((name, json.load(f)))
    results = []
    for pair in args.pairs:
        if ":" not in pair:
            sys.exit(f"paired.py: '{pair}' is not A:B")
        a, b = pair.split(":", 1)
        results.append(compare(reports, a, b, z))
    pct = lambda x: f"{100 * x:.1f}"
    level = f"{100 * args.level:g}%"
    def seeds(r):
        s = [ep["seed"] for e in r["episodes"] for run in e["runs"] for ep in run]
        return f"{min(s):,}-{max(s):,}" if s else "none"

    sources = "; ".join(f"`{n}` ({r.get('seed_range', '?')} seeds {seeds(r)} per variant; {r.get('invocation') or r.get('command', '')})" for n, r in reports)
    command = ["python3 scripts/paired.py", args.report, *[f"'{p}'" if "[" in p else p for p in args.pairs]]
    command += [f"--also {n}" for n in args.also] + ([f"--level {args.level:g}"] if args.level != 0.95 else [])
    command += [f"--out {args.out}"] if args.out else []
    lines = [
        f"# Paired comparison: {', '.join(args.pairs)}",
        "",
        f"From {sources}" + (", pooled" if args.also else "") + ", by",
        "",
        "```",
        " ".join(command),
        "```",
        "",
        "Each episode is played by both rows on the same seed, so the rows are compared pair by pair:",
        f"the difference in success has a {level} interval for paired proportions (Newcombe's method 10),",
        "and the exact McNemar test counts the episodes only one of the two solved. A difference is",
        "called only where its interval excludes 0.",
        "",
        f"| A | B | episodes | both | only A | only B | neither | A % | B % | A − B (pp) [{level}] | McNemar p | called |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['a']} | {r['b']} | {r['episodes']} | {r['both']} | {r['only_a']} | {r['only_b']} | {r['neither']} | "
            f"{pct(r['success_a'])} | {pct(r['success_b'])} | {pct(r['difference'])} [{pct(r['difference_lo'])}, {pct(r['difference_hi'])}] | "
            f"{r['mcnemar_p']:.3f} | {r['called']} |"
        )
    lines += ["", "## Where they differ (episodes only one row solved, by variant)", ""]
    for r in results:
        diff = {v: c for v, c in r["per_variant"].items() if c["only_a"] or c["only_b"]}
        text = ", ".join(f"{v} {c['only_a']}/{c['only_b']}" for v, c in sorted(diff.items())) or "none"
        lines.append(f"- {r['a']} / {r['b']} (only A / only B): {text}")
    md = "\n".join(lines) + "\n"
    print(md)
    if args.out:
        with open(args.out + ".md", "w") as f:
            f.write(md)
        with open(args.out + ".json", "w") as f:
            json.dump({"reports": [n for n, _ in reports], "seed_range": reports[0][1].get("seed_range"), "level": args.level, "pairs": results}, f, indent=2)
            f.write("\n")


if __name__ == "__main__":
    main()
