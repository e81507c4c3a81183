#!/usr/bin/env python3
"""Where structure should matter (docs/results/structure.md + .json): the sections of the
structure experiments, each from the evaluation records that its command wrote (the JSON of
`istar eval --report`, one file per training run), with per-seed rates, the mean over training
seeds with a t-interval over seeds, and an ordering called only where the intervals separate.

    python3 scripts/structure.py [--runs docs/results/structure-runs] [--out docs/results/structure]

Sections (a section whose records are absent says so):
- horizon: Proposition 1. `goal`, `subs` and iSTAR trained on horizon-1..4, evaluated on
  horizon-1..6 (`bash scripts/structure.sh horizon`); records `horizon-METHOD-sSEED.json`.
- relational: the low-information regime. `goal`, `subs` and iSTAR trained on every-colour and
  not-shape, evaluated on those and on their held-out twins (`bash scripts/structure.sh
  relational`); records `relational-METHOD-sSEED.json`.
- label noise: iSTAR trained on the full suite with a noisy annotator (`bash scripts/structure.sh
  label-noise`); records `label-noise-LEVEL[-refined]-sSEED.json` and their labelling reports
  `...-labels.json`; the 0% level is the table's iSTAR (`--zero`, default
  docs/results/realworld-runs/istar-s*.json).
"""
import argparse
import glob
import json
import os
import re
import sys

from stats import interval, over_seeds, pct, separated, signed, wilson

METHODS = ["istar", "subs", "goal"]
COLOURS = {"istar": "#1f77b4", "subs": "#2ca02c", "goal": "#d62728"}
TRAINED_T = 4


def not_run(section):
    """A section whose records are absent: the command that makes them."""
    return [f"Not run yet: `bash scripts/structure.sh {section}` trains the runs and records them.", ""]


def load_family(runs, family, key=lambda variant: variant):
    """{method: {seed: {key(variant): [episodes]}}} from the records FAMILY-METHOD-sSEED.json,
    and the records' settings."""
    out, settings = {}, []
    for path in sorted(glob.glob(os.path.join(runs, f"{family}-*-s*.json"))):
        m = re.match(family + r"-(\w+)-s(\d+)\.json$", os.path.basename(path))
        if not m:
            continue
        method, seed = m.group(1), int(m.group(2))
        with open(path) as f:
            rec = json.load(f)
        settings.append({"file": path, "seed_range": rec.get("seed_range"), "config": rec.get("config"), "invocation": rec.get("invocation")})
        for row in rec["episodes"]:
            for run in row["runs"]:
                for ep in run:
                    out.setdefault(method, {}).setdefault(seed, {}).setdefault(key(ep["variant"]), []).append(ep)
    return out, settings


def load_horizon(runs):
    """{method: {seed: {T: [episodes]}}} and the records' settings."""
    return load_family(runs, "horizon", key=lambda v: int(v.rsplit("-", 1)[1]))


def progress_of(ep, t):
    p = ep.get("progress")
    return (p[0] / p[1]) if p else (1.0 if ep["success"] else 0.0)


def horizon_section(runs):
    data, settings = load_horizon(runs)
    if not data:
        return None
    ts = sorted({t for m in data.values() for s in m.values() for t in s})
    result = {"trained_on": list(range(1, TRAINED_T + 1)), "evaluated": ts, "records": settings, "methods": {}}
    for method in [m for m in METHODS if m in data] + [m for m in data if m not in METHODS]:
        seeds = data[method]
        per_t = {}
        for t in ts:
            succ = {s: sum(e["success"] for e in eps[t]) / len(eps[t]) for s, eps in seeds.items() if t in eps}
            prog = {s: sum(progress_of(e, t) for e in eps[t]) / len(eps[t]) for s, eps in seeds.items() if t in eps}
            k = sum(sum(e["success"] for e in eps[t]) for eps in seeds.values() if t in eps)
            n = sum(len(eps[t]) for eps in seeds.values() if t in eps)
            per_t[t] = {
                "per_seed_success": succ,
                "success": over_seeds(list(succ.values())),
                "per_seed_progress": prog,
                "progress": over_seeds(list(prog.values())),
                "pooled_wilson_ignoring_seed_variance": {"k": k, "n": n, "lo": wilson(k, n)[0], "hi": wilson(k, n)[1]},
            }
        result["methods"][method] = per_t
    # Proposition 1: does iSTAR's advantage grow with T? Per training seed, the least-squares
    # slope over T of (iSTAR's success - the baseline's), seeds paired by index; then the
    # interval over seeds of that slope.
    result["gap_slope"] = {}
    if "istar" in data:
        for base in [m for m in ("goal", "subs") if m in data]:
            common = sorted(set(data["istar"]) & set(data[base]))
            slopes = []
            for s in common:
                xs = [t for t in ts if t in data["istar"][s] and t in data[base][s]]
                if len(xs) < 2:
                    continue
                rate = lambda m, t: sum(e["success"] for e in data[m][s][t]) / len(data[m][s][t])
                ys = [rate("istar", t) - rate(base, t) for t in xs]
                mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
                slopes.append(sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs))
            st = over_seeds(slopes)
            verdict = "not measured"
            if st and st["lo"] is not None:
                verdict = "grows with T" if st["lo"] > 0 else "shrinks with T" if st["hi"] < 0 else "not separated from a constant gap"
            elif st:
                verdict = "one seed: no interval"
            result["gap_slope"][base] = {"per_seed": slopes, "slope": st, "verdict": verdict}
    return result


class Chart:
    """A line chart as SVG: a title, a grid of y ticks, x tick labels and an x label, series of
    means with their intervals as error bars, a legend on the right; y values are clamped."""

    def __init__(self, size, margins, title, xs, ys):
        (self.w, self.h), (self.left, self.right, self.top, self.bottom) = size, margins
        self.xs, self.ys, self.legends = xs, ys, 0
        self.out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.w}" height="{self.h}" font-family="sans-serif" font-size="12">',
                    f'<rect width="{self.w}" height="{self.h}" fill="white"/>', f'<text x="{self.left}" y="20" font-size="14">{title}</text>']

    def x(self, v):
        (a, b) = self.xs
        return self.left + (v - a) / max(1e-12, b - a) * (self.w - self.left - self.right)

    def y(self, v):
        (a, b) = self.ys
        return self.top + (b - max(a, min(b, v))) / (b - a) * (self.h - self.top - self.bottom)

    def shade_from(self, x0, label):
        """A grey band from x0 to the right edge of the plot, labelled at its foot."""
        x, h = self.x(x0), self.h - self.top - self.bottom
        self.out.append(f'<rect x="{x:.1f}" y="{self.top}" width="{self.w - self.right - x:.1f}" height="{h}" fill="#f2f2f2"/>')
        self.out.append(f'<text x="{x + 4:.1f}" y="{self.h - self.bottom - 6}" fill="#666">{label}</text>')

    def axes(self, yticks, xticks, xlabel):
        """Grid lines at the y ticks (as %), the x ticks as (value, label), the x axis' label."""
        for v in yticks:
            self.out.append(f'<line x1="{self.left}" x2="{self.w - self.right}" y1="{self.y(v):.1f}" y2="{self.y(v):.1f}" stroke="#ddd"/>')
            self.out.append(f'<text x="{self.left - 6}" y="{self.y(v) + 4:.1f}" text-anchor="end">{int(round(100 * v))}%</text>')
        for v, label in xticks:
            self.out.append(f'<text x="{self.x(v):.1f}" y="{self.h - self.bottom + 16}" text-anchor="middle">{label}</text>')
        self.out.append(f'<text x="{(self.left + self.w - self.right) / 2:.1f}" y="{self.h - 8}" text-anchor="middle">{xlabel}</text>')

    def line(self, points, colour, dash=""):
        """A polyline through (x, y) points."""
        dashed = f' stroke-dasharray="{dash}"' if dash else ""
        pts = " ".join(f"{self.x(a):.1f},{self.y(b):.1f}" for a, b in points)
        self.out.append(f'<polyline fill="none" stroke="{colour}" stroke-width="2"{dashed} points="{pts}"/>')

    def means(self, points, colour, r=3):
        """Dots at (x, stats) means, with the stats' interval (where there is one) as a bar."""
        for x, st in points:
            self.out.append(f'<circle cx="{self.x(x):.1f}" cy="{self.y(st["mean"]):.1f}" r="{r}" fill="{colour}"/>')
            if st["lo"] is not None:
                self.out.append(f'<line x1="{self.x(x):.1f}" x2="{self.x(x):.1f}" y1="{self.y(st["lo"]):.1f}" y2="{self.y(st["hi"]):.1f}" stroke="{colour}"/>')

    def legend(self, colour, name, dash=""):
        ly = self.top + 16 + 18 * self.legends
        self.legends += 1
        dashed = f' stroke-dasharray="{dash}"' if dash else ""
        self.out.append(f'<line x1="{self.w - self.right + 10}" x2="{self.w - self.right + 28}" y1="{ly}" y2="{ly}" stroke="{colour}" stroke-width="2"{dashed}/>')
        self.out.append(f'<text x="{self.w - self.right + 32}" y="{ly + 4}">{name}</text>')

    def write(self, path):
        with open(path, "w") as f:
            f.write("\n".join(self.out + ["</svg>"]) + "\n")


def svg_plot(section, key, title, path):
    """Mean over seeds against T per method, with the interval over seeds as error bars."""
    ts = section["evaluated"]
    c = Chart((520, 320), (56, 130, 34, 44), title, (ts[0], max(ts[-1], ts[0] + 1)), (0.0, 1.0))
    c.shade_from(section["trained_on"][-1] + 0.5, "beyond training")
    c.axes([0, 0.25, 0.5, 0.75, 1], [(t, t) for t in ts], "T (subtasks the scene makes necessary)")
    for method, per_t in section["methods"].items():
        colour = COLOURS.get(method, "#555")
        pts = [(t, per_t[t][key]) for t in ts if per_t.get(t) and per_t[t][key]]
        c.line([(t, st["mean"]) for t, st in pts], colour)
        c.means(pts, colour)
        seeds = max((st["seeds"] for _, st in pts), default=0)
        c.legend(colour, f'{method} ({seeds} seed{"s" if seeds != 1 else ""})')
    c.write(path)


def horizon_markdown(section, out_base):
    lines = ["## Horizon sweep (Proposition 1)", ""]
    if section is None:
        return lines + not_run("horizon")
    claim = ("**The paper's claim (Proposition 1):** the structured policy's advantage over the unstructured one "
             "grows with the horizon T.")
    ranges = sorted({r["seed_range"] or "?" for r in section["records"]})
    lines += [claim, "",
              f"`goal`, `subs` and iSTAR trained by `istar train`'s recipe on horizon-1 to horizon-{TRAINED_T} (training seeds "
              "from 0), evaluated on horizon-1 to horizon-6: T = 5 and 6 are longer than anything in training. "
              f"Evaluation on {', '.join(ranges)} seeds; no choice was made on them. Success is the mean over training seeds "
              "with a 95% t-interval over seeds (clipped to [0, 100]); progress is the share of the T subtasks done at the end (the horizon "
              "family's staged score: the lid opened, each object in, the lid closed with all in).", ""]
    for key, name in (("success", "Success"), ("progress", "Progress (subtasks done / T)")):
        lines += [f"### {name}", "", "| T | " + " | ".join(section["methods"]) + " |", "|---|" + "---|" * len(section["methods"])]
        for t in section["evaluated"]:
            cells = [interval(per_t.get(t, {}).get(key)) for per_t in section["methods"].values()]
            lines.append(f"| {t}{' (beyond training)' if t > TRAINED_T else ''} | " + " | ".join(cells) + " |")
        lines.append("")
        svg = f"{out_base}-horizon-{key}.svg"
        svg_plot(section, key, f"{name} against T", svg)
        lines += [f"![{name} against T]({os.path.basename(svg)})", ""]
    lines += ["### Per training seed (success %)", "", "| method | seed | " + " | ".join(f"T={t}" for t in section["evaluated"]) + " |",
              "|---|---|" + "---|" * len(section["evaluated"])]
    for method, per_t in section["methods"].items():
        seeds = sorted({s for t in per_t.values() for s in t["per_seed_success"]})
        for s in seeds:
            lines.append(f"| {method} | {s} | " + " | ".join(pct(per_t[t]["per_seed_success"].get(s)) for t in section["evaluated"]) + " |")
    lines += ["", "Pooled Wilson intervals (episodes of every seed together, **ignoring seed variance**):", "",
              "| T | " + " | ".join(section["methods"]) + " |", "|---|" + "---|" * len(section["methods"])]
    for t in section["evaluated"]:
        cells = []
        for per_t in section["methods"].values():
            p = per_t.get(t, {}).get("pooled_wilson_ignoring_seed_variance")
            cells.append("–" if not p else f"{p['k']}/{p['n']} [{pct(p['lo'])}, {pct(p['hi'])}]")
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    lines += ["", "### Orderings (intervals over seeds)", ""]
    methods = list(section["methods"])
    if "istar" in methods:
        for base in [m for m in methods if m != "istar"]:
            calls = []
            for t in section["evaluated"]:
                a, b = section["methods"]["istar"].get(t, {}).get("success"), section["methods"][base].get(t, {}).get("success")
                v = separated(a, b)
                calls.append(f"T={t}: {'iSTAR ' + v if v in ('ahead', 'behind') else v}")
            lines.append(f"- iSTAR against `{base}`: " + "; ".join(calls) + ".")
    lines += ["", "### Does the gap grow with T?", ""]
    for base, g in section["gap_slope"].items():
        s = g["slope"]
        val = "–" if not s else (f"{100 * s['mean']:+.1f} points per subtask" + (f" [{100 * s['lo']:+.1f}, {100 * s['hi']:+.1f}]" if s["lo"] is not None else ""))
        lines.append(f"- iSTAR − `{base}`: least-squares slope over T, per training seed then over seeds: {val}: **{g['verdict']}**.")
    verdicts = [g["verdict"] for g in section["gap_slope"].values()]
    holds = "holds here" if verdicts and all(v == "grows with T" for v in verdicts) else "is not shown here"
    lines += ["", f"**In one sentence:** Proposition 1 {holds} (" + ("; ".join(f"against {b}: {g['verdict']}" for b, g in section["gap_slope"].items()) or "no baseline measured") + ").", ""]
    return lines


REL_TRAINED = ["every-colour", "not-shape"]
REL_HELD_OUT = ["every-colour-held-out", "not-shape-held-out"]


def share(eps, f):
    return sum(f(e) for e in eps) / len(eps) if eps else None


def relational_section(runs):
    data, settings = load_family(runs, "relational")
    if not data:
        return None
    groups = [("trained pairs", REL_TRAINED), ("held-out pairs", REL_HELD_OUT)] + [(v, [v]) for v in REL_TRAINED + REL_HELD_OUT]
    result = {"trained_on": REL_TRAINED, "held_out": REL_HELD_OUT, "records": settings, "methods": {}}
    for method in [m for m in METHODS if m in data] + [m for m in data if m not in METHODS]:
        per_group = {}
        for name, variants in groups:
            eps_of = {s: [e for v in variants for e in by_v.get(v, [])] for s, by_v in data[method].items()}
            eps_of = {s: eps for s, eps in eps_of.items() if eps}
            succ = {s: share(eps, lambda e: e["success"]) for s, eps in eps_of.items()}
            wrong = {s: share(eps, lambda e: (e.get("wrong_in") or 0) > 0) for s, eps in eps_of.items()}
            rb = {}
            for s, eps in eps_of.items():
                c = sum(e["subtask_correct"][0] for e in eps if e.get("subtask_correct"))
                t = sum(e["subtask_correct"][1] for e in eps if e.get("subtask_correct"))
                if t:
                    rb[s] = c / t
            k = sum(sum(e["success"] for e in eps) for eps in eps_of.values())
            n = sum(len(eps) for eps in eps_of.values())
            per_group[name] = {
                "per_seed_success": succ,
                "success": over_seeds(list(succ.values())),
                "per_seed_wrong_in": wrong,
                "wrong_in": over_seeds(list(wrong.values())),
                "per_seed_read_back": rb,
                "read_back": over_seeds(list(rb.values())) if rb else None,
                "pooled_wilson_ignoring_seed_variance": {"k": k, "n": n, "lo": wilson(k, n)[0], "hi": wilson(k, n)[1]} if n else None,
            }
        result["methods"][method] = per_group
    # Does structure help more on the pairs training never showed? Per training seed (paired by
    # index), iSTAR's success minus the baseline's on the held-out pairs, minus the same on the
    # trained ones; then the interval over seeds.
    result["gap_change"] = {}
    if "istar" in data:
        for base in [m for m in ("goal", "subs") if m in data]:
            seeds = sorted(set(data["istar"]) & set(data[base]))
            rate = lambda m, s, g: result["methods"][m][g]["per_seed_success"].get(s)
            diffs = []
            for s in seeds:
                vals = [rate("istar", s, "held-out pairs"), rate(base, s, "held-out pairs"), rate("istar", s, "trained pairs"), rate(base, s, "trained pairs")]
                if None not in vals:
                    diffs.append((vals[0] - vals[1]) - (vals[2] - vals[3]))
            result["gap_change"][base] = {"per_seed": diffs, "change": over_seeds(diffs)}
    return result


def relational_markdown(section):
    lines = ["## The low-information regime: relational goals", ""]
    if section is None:
        return lines + not_run("relational")
    ranges = sorted({r["seed_range"] or "?" for r in section["records"]})
    methods = list(section["methods"])
    lines += ["**The paper's claim:** structure helps most where perception says little and the instruction says a lot, "
              "e.g. relational instructions.", "",
              "Goals that say which objects go into the container by a relation, not by naming them: \"put every red object "
              "into the container\" (`every-colour`), \"put the objects that are not cylinders into the container\" "
              "(`not-shape`), beside objects the relation leaves out, the lid closed half of the time. `goal`, `subs` (given "
              "the resolved plan, as always) and iSTAR trained by `istar train`'s recipe on those two (training seeds from 0); "
              "evaluated on them and on their held-out twins, whose objects to move include a colour × shape pair that no "
              "training scene shows (`sim::tasks::HELD_OUT_PAIRS`). "
              f"Evaluation on {', '.join(ranges)} seeds, 50 per variant; no choice was made on them. Mean over training seeds "
              "with a 95% t-interval over seeds (clipped to [0, 100]).", ""]
    for key, name in (("success", "Success"), ("wrong_in", "Episodes ending with a left-out object in the container"), ("read_back", "Read-back names the subtask the scene needs next")):
        lines += [f"### {name} (%)", "", "| variants | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
        for g in section["methods"][methods[0]]:
            lines.append(f"| {g} | " + " | ".join(interval(section["methods"][m].get(g, {}).get(key)) for m in methods) + " |")
        lines.append("")
    lines += ["### Per training seed (success %, trained / held-out pairs)", "", "| method | " + " | ".join(f"seed {s}" for s in sorted({s for m in methods for s in section["methods"][m]["trained pairs"]["per_seed_success"]})) + " |"]
    seeds = sorted({s for m in methods for s in section["methods"][m]["trained pairs"]["per_seed_success"]})
    lines.append("|---|" + "---|" * len(seeds))
    for m in methods:
        g = section["methods"][m]
        lines.append(f"| {m} | " + " | ".join(f"{pct(g['trained pairs']['per_seed_success'].get(s))} / {pct(g['held-out pairs']['per_seed_success'].get(s))}" for s in seeds) + " |")
    lines += ["", "Pooled Wilson intervals (episodes of every seed together, **ignoring seed variance**):", "",
              "| variants | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for g in section["methods"][methods[0]]:
        cells = []
        for m in methods:
            p = section["methods"][m].get(g, {}).get("pooled_wilson_ignoring_seed_variance")
            cells.append("–" if not p else f"{p['k']}/{p['n']} [{pct(p['lo'])}, {pct(p['hi'])}]")
        lines.append(f"| {g} | " + " | ".join(cells) + " |")
    lines += ["", "### Orderings (intervals over seeds)", ""]
    verdicts = []
    if "istar" in methods:
        for base in [m for m in methods if m != "istar"]:
            calls = []
            for g in ("trained pairs", "held-out pairs"):
                v = separated(section["methods"]["istar"][g]["success"], section["methods"][base][g]["success"])
                calls.append(f"{g}: {'iSTAR ' + v if v in ('ahead', 'behind') else v}")
                verdicts.append(v)
            ch = section["gap_change"].get(base, {}).get("change")
            calls.append(f"the gap on held-out pairs minus the gap on trained ones: {signed(ch)} points")
            lines.append(f"- iSTAR against `{base}`: " + "; ".join(calls) + ".")
    holds = "holds here" if verdicts and all(v == "ahead" for v in verdicts) else "is not shown here"
    lines += ["", f"**In one sentence:** the claim {holds} (iSTAR is called ahead only where its interval over seeds "
              "clears the baseline's).", ""]
    return lines


# The authors' release (rebuttal figure): LIBERO-Long success against subtask-label noise.
RELEASE_NOISE = [(0.0, 0.922), (0.02, 0.926), (0.05, 0.920), (0.10, 0.902), (0.20, 0.862)]


def success_of(path):
    with open(path) as f:
        rec = json.load(f)
    eps = [ep for row in rec["episodes"] for run in row["runs"] for ep in run]
    return (sum(e["success"] for e in eps) / len(eps) if eps else None), len(eps), rec.get("seed_range")


def noise_section(runs, zero_glob):
    levels = {}
    for path in sorted(glob.glob(os.path.join(runs, "label-noise-*-s*.json"))):
        m = re.match(r"label-noise-([0-9.]+)(-refined)?-s(\d+)\.json$", os.path.basename(path))
        if not m:
            continue
        key = (float(m.group(1)), bool(m.group(2)))
        rate, n, rng = success_of(path)
        labels_path = path[:-5] + "-labels.json"
        labels = None
        if os.path.exists(labels_path):
            with open(labels_path) as f:
                lr = json.load(f)
            labels = {k: lr.get(k) for k in ("segments", "flagged_segments", "flagged_wrong", "refined", "refined_fixed", "refined_broken", "query_accuracy")}
        levels.setdefault(key, []).append({"seed": int(m.group(3)), "success": rate, "episodes": n, "seed_range": rng, "labels": labels, "file": path})
    if not levels:
        return None
    for path in sorted(glob.glob(zero_glob)):
        m = re.search(r"-s(\d+)\.json$", path)
        rate, n, rng = success_of(path)
        levels.setdefault((0.0, False), []).append({"seed": int(m.group(1)) if m else None, "success": rate, "episodes": n, "seed_range": rng, "labels": None, "file": path})
    rows = []
    for (level, refined), seeds in sorted(levels.items()):
        rows.append({"level": level, "refined": refined, "seeds": sorted(seeds, key=lambda r: r["seed"] or 0),
                     "success": over_seeds([r["success"] for r in seeds if r["success"] is not None])})
    return {"rows": rows, "release": RELEASE_NOISE}


def noise_svg(section, path):
    """Success over seeds against the annotator's noise, beside the release's curve."""
    c = Chart((580, 300), (56, 180, 34, 44), "Success against label noise", (0.0, 0.2), (0.5, 1.0))
    c.axes([0.5, 0.6, 0.7, 0.8, 0.9, 1.0], [(v, f"{int(round(100 * v))}%") for v in [0, 0.05, 0.1, 0.15, 0.2]], "annotator label noise")
    c.line(section["release"], "#999", dash="4 3")
    plain = [r for r in section["rows"] if not r["refined"] and r["success"]]
    c.line([(r["level"], r["success"]["mean"]) for r in plain], "#1f77b4")
    for r in section["rows"]:
        if r["success"]:
            c.means([(r["level"], r["success"])], "#ff7f0e" if r["refined"] else "#1f77b4", r=4)
    c.legend("#1f77b4", "iSTAR, this suite")
    c.legend("#ff7f0e", "flagged refined")
    c.legend("#999", "release, LIBERO-Long", dash="4 3")
    c.write(path)


def noise_markdown(section, out_base):
    lines = ["## Label noise", ""]
    if section is None:
        return lines + not_run("label-noise")
    lines += ["**The release's claim:** success falls from 92.2% to 86.2% from 0 to 20% subtask-label noise "
              "(LIBERO-Long, the authors' rebuttal figure: 92.2 / 92.6 / 92.0 / 90.2 / 86.2 at 0 / 2 / 5 / 10 / 20%).", "",
              "iSTAR trained by the recipe on the full suite; the annotator is the predicate labeller wrong at the given rate, "
              "5 votes per segment, majority, flagged where at most 3 of 5 agree; 0% is the table's iSTAR runs. Success on the "
              "suite's test seeds (50 per variant), mean over training seeds with a 95% t-interval over seeds.", "",
              "| noise | flagged refined | seeds | success (mean [95% over seeds]) | per seed | flagged segments (wrong) | refined: fixed / broken |",
              "|---|---|---|---|---|---|---|"]
    for r in section["rows"]:
        per = ", ".join(f"{pct(x['success'])} (s{x['seed']})" for x in r["seeds"])
        fl = [x["labels"] for x in r["seeds"] if x["labels"]]
        flagged = "; ".join(f"{l['flagged_segments']} of {l['segments']} ({l['flagged_wrong']})" for l in fl) or "–"
        refined = "; ".join(f"{l['refined_fixed']} / {l['refined_broken']}" for l in fl if l.get("refined")) or "–"
        lines.append(f"| {100 * r['level']:g}% | {'yes' if r['refined'] else 'no'} | {len(r['seeds'])} | {interval(r['success'])} | {per} | {flagged} | {refined} |")
    svg = f"{out_base}-label-noise.svg"
    noise_svg(section, svg)
    lines += ["", f"![Success against label noise]({os.path.basename(svg)})", ""]
    zero = next((r for r in section["rows"] if r["level"] == 0 and not r["refined"]), None)
    top = next((r for r in section["rows"] if r["level"] == 0.2 and not r["refined"]), None)
    if zero and top and zero["success"] and top["success"]:
        v = separated(zero["success"], top["success"])
        said = {"ahead": "0% is ahead of 20%: noise costs success here", "behind": "20% is ahead of 0%", }.get(v, v)
        lines += [f"**In one sentence:** 0% against 20%: {said} (the release lost 6.0 points).", ""]
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default="docs/results/structure-runs", help="the folder of evaluation records")
    ap.add_argument("--out", default="docs/results/structure", help="write OUT.md, OUT.json and OUT-*.svg")
    ap.add_argument("--zero", default="docs/results/realworld-runs/istar-s*.json", help="the 0%% label-noise records (a glob)")
    args = ap.parse_args()
    if not os.path.isdir(args.runs):
        sys.exit(f"structure.py: no folder {args.runs} (the sections' commands write their records there)")
    horizon = horizon_section(args.runs)
    noise = noise_section(args.runs, args.zero)
    relational = relational_section(args.runs)
    md = ["# Where structure should matter", "",
          "Regenerated from the evaluation records in `" + args.runs + "` by",
          "", "```", f"python3 scripts/structure.py --runs {args.runs} --out {args.out}", "```", "",
          "Seeds: training from 0, validation from 500,000 (every choice), test from 1,000,000 (once per reported model). "
          "An ordering is called only where the 95% intervals over training seeds separate; otherwise \"not separated\".", ""]
    md += noise_markdown(noise, args.out)
    md += horizon_markdown(horizon, args.out)
    md += relational_markdown(relational)
    with open(args.out + ".md", "w") as f:
        f.write("\n".join(md))
    with open(args.out + ".json", "w") as f:
        json.dump({"command": f"python3 scripts/structure.py --runs {args.runs} --out {args.out}", "label_noise": noise, "horizon": horizon, "relational": relational}, f, indent=1)
        f.write("\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
