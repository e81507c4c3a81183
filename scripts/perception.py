#!/usr/bin/env python3
"""Does structure help more when the scene says less? Each training run's lid-conditioned
episodes with a detector's view (`istar eval --perception camera`) beside the same episodes
with exact poses (its record on the test seeds), per run and over training seeds.

    python3 scripts/perception.py --camera docs/results/realworld-runs/perception \
        --exact docs/results/realworld-runs --out docs/results/perception-paired

Records are `METHOD-sSEED.json` (`istar eval --report` JSON) in both folders. For each run: its
success on the camera records' variants, exact and with the camera, and the change. Then, per
training seed, iSTAR's success minus each baseline's, exact and with the camera, and how that
gap changes; intervals are 95% t-intervals over training seeds (scripts/stats.py), and an
ordering is called only where they exclude zero.
"""
import argparse
import glob
import json
import os
import re
import sys

from stats import over_seeds

METHODS = ["istar", "goal", "subs"]


def episodes(path):
    with open(path) as f:
        rec = json.load(f)
    return [ep for row in rec["episodes"] for run in row["runs"] for ep in run], rec


def runs(folder):
    """{(method, seed): path} of a folder's records."""
    out = {}
    for path in glob.glob(os.path.join(folder, "*-s*.json")):
        m = re.match(r"(\w+)-s(\d+)\.json$", os.path.basename(path))
        if m and m.group(1) in METHODS:
            out[(m.group(1), int(m.group(2)))] = path
    return out


def pct(x):
    return "–" if x is None else f"{100 * x:.1f}"


def signed(s):
    if s is None:
        return "–"
    if s["lo"] is None:
        return f"{100 * s['mean']:+.1f} (1 seed)"
    return f"{100 * s['mean']:+.1f} [{100 * s['lo']:+.1f}, {100 * s['hi']:+.1f}]"


def verdict(s):
    if s is None or s["lo"] is None:
        return "no interval"
    return "above zero" if s["lo"] > 0 else "below zero" if s["hi"] < 0 else "not separated from zero"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--camera", default="docs/results/realworld-runs/perception")
    ap.add_argument("--exact", default="docs/results/realworld-runs")
    ap.add_argument("--out", default="docs/results/perception-paired")
    a = ap.parse_args()
    camera, exact = runs(a.camera), runs(a.exact)
    if not camera:
        sys.exit(f"perception.py: no camera records in {a.camera}")
    rows, variants, seed_range = [], None, set()
    for key in sorted(camera, key=lambda k: (METHODS.index(k[0]), k[1])):
        cam, rec = episodes(camera[key])
        seed_range.add(rec.get("seed_range"))
        vs = sorted({e["variant"] for e in cam})
        variants = variants or vs
        if key not in exact:
            print(f"perception.py: no exact record for {key[0]} seed {key[1]}; left out", file=sys.stderr)
            continue
        ex_all, _ = episodes(exact[key])
        ex = {(e["variant"], e["seed"]): e for e in ex_all}
        pairs = [(ex.get((e["variant"], e["seed"])), e) for e in cam]
        if any(p is None for p, _ in pairs):
            sys.exit(f"perception.py: {exact[key]} lacks episodes of {camera[key]}")
        per_variant = {}
        for v in vs:
            pv = [(x, c) for x, c in pairs if c["variant"] == v]
            per_variant[v] = {"exact": sum(x["success"] for x, _ in pv) / len(pv), "camera": sum(c["success"] for _, c in pv) / len(pv), "episodes": len(pv)}
        rows.append({
            "method": key[0],
            "seed": key[1],
            "episodes": len(pairs),
            "exact": sum(x["success"] for x, _ in pairs) / len(pairs),
            "camera": sum(c["success"] for _, c in pairs) / len(pairs),
            "both": sum(x["success"] and c["success"] for x, c in pairs),
            "only_exact": sum(x["success"] and not c["success"] for x, c in pairs),
            "only_camera": sum(c["success"] and not x["success"] for x, c in pairs),
            "per_variant": per_variant,
        })
    by = {(r["method"], r["seed"]): r for r in rows}
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    summary = {}
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        summary[m] = {k: over_seeds([r[k] for r in rs]) for k in ("exact", "camera")}
        summary[m]["change"] = over_seeds([r["camera"] - r["exact"] for r in rs])
    gaps = {}
    if "istar" in methods:
        for base in [m for m in methods if m != "istar"]:
            seeds = sorted({s for (m, s) in by if m == "istar"} & {s for (m, s) in by if m == base})
            g_exact = [by[("istar", s)]["exact"] - by[(base, s)]["exact"] for s in seeds]
            g_cam = [by[("istar", s)]["camera"] - by[(base, s)]["camera"] for s in seeds]
            gaps[base] = {"seeds": seeds, "exact": over_seeds(g_exact), "camera": over_seeds(g_cam),
                          "change": over_seeds([c - e for c, e in zip(g_cam, g_exact)])}
    cmd = f"python3 scripts/perception.py --camera {a.camera} --exact {a.exact} --out {a.out}"
    md = ["# A detector's view against exact poses, episode by episode", "", "Regenerated by", "", "```", cmd, "```", "",
          f"Seeds: {', '.join(sorted(s or '?' for s in seed_range))} seeds of {', '.join(variants or [])} (50 each per run); "
          "the same episodes as each run's exact-perception record, so every run is compared with itself. No choice was made "
          "on these seeds. Intervals: 95% t-intervals over training seeds.", "",
          "| method | seed | exact | camera | change | solved both / only exact / only camera |", "|---|---|---|---|---|---|"]
    for r in rows:
        md.append(f"| {r['method']} | {r['seed']} | {pct(r['exact'])} | {pct(r['camera'])} | {100 * (r['camera'] - r['exact']):+.1f} | "
                  f"{r['both']} / {r['only_exact']} / {r['only_camera']} |")
    md += ["", "Over training seeds (mean [95% over seeds]):", "", "| method | seeds | exact | camera | change (points) |", "|---|---|---|---|---|"]
    for m in methods:
        s = summary[m]
        md.append(f"| {m} | {s['exact']['seeds']} | {pct(s['exact']['mean'])} | {pct(s['camera']['mean'])} | {signed(s['change'])} |")
    md += ["", "Per variant (success %, exact → camera, pooled over the method's seeds):", "",
           "| variant | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for v in variants or []:
        cells = []
        for m in methods:
            rs = [r["per_variant"][v] for r in rows if r["method"] == m and v in r["per_variant"]]
            n = sum(x["episodes"] for x in rs)
            e = sum(x["exact"] * x["episodes"] for x in rs) / n
            c = sum(x["camera"] * x["episodes"] for x in rs) / n
            cells.append(f"{pct(e)} → {pct(c)}")
        md.append(f"| {v} | " + " | ".join(cells) + " |")
    md += ["", "**Does structure help more when the scene says less?** iSTAR's success minus the baseline's, per training seed "
           "(paired by seed), exact and with the camera, and the change of that gap (points):", ""]
    for base, g in gaps.items():
        md.append(f"- against `{base}` (seeds {', '.join(map(str, g['seeds']))}): exact {signed(g['exact'])}, camera "
                  f"{signed(g['camera'])}; change {signed(g['change'])}: **{verdict(g['change'])}**.")
    holds = gaps and all(verdict(g["change"]) == "above zero" for g in gaps.values())
    against = [b for b, g in gaps.items() if verdict(g["change"]) == "below zero"]
    if holds:
        said = "the claim holds here: iSTAR's advantage grows when the scene is seen as a detector sees it"
    elif against:
        said = ("the claim does not hold here, and against " + " and ".join(f"`{b}`" for b in against)
                + " the opposite shows: iSTAR's advantage shrinks when the scene is seen as a detector sees it")
    else:
        said = "the claim is not shown here: iSTAR's advantage does not change measurably when the scene is seen as a detector sees it"
    md += ["", f"**In one sentence:** {said}.", ""]
    with open(a.out + ".md", "w") as f:
        f.write("\n".join(md))
    with open(a.out + ".json", "w") as f:
        json.dump({"command": cmd, "variants": variants, "runs": rows, "over_seeds": summary, "gaps": gaps}, f, indent=1)
        f.write("\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
