#!/usr/bin/env python3
"""What the lid-closed Stack & Place episodes of trained weights look like, query by query.

Runs `istar trace` (the policy's episode with the expert re-planned from every state) on the
first validation seeds of `stack-place-lid-closed` for each weight file, and reports per
episode: when the stack was made (the first query that needs "open the lid"), when the lid was
open (the first query that needs "put the stacked objects into the container"), whether it
fell shut again (a later query needs "open the lid" once more), what the gripper held after
the lid was open, the largest tool tilt of the episode, and the outcome. Writes markdown and
JSON (`--out PREFIX`: PREFIX.md and PREFIX.json).

    python3 scripts/stack-place-traces.py [--istar BIN] [--seed 500000] [--episodes 10]
                                          --out docs/results/stack-place-traces NAME=WEIGHTS...
"""
import argparse
import json
import subprocess

OPEN = "open the lid"
PLACE = "put the stacked objects into the container"


def summarise(trace):
    rows = trace["rows"]
    needed = [r["needed"] for r in rows]
    stacked = next((i for i, n in enumerate(needed) if n == OPEN), None)
    opened = next((i for i, n in enumerate(needed) if n == PLACE), None)
    fell_shut = opened is not None and any(n == OPEN for n in needed[opened:])
    held = sorted({r["held"] for r in rows[opened:] if r["held"]}) if opened is not None else []
    read_back = [r for r in rows if r["read_back"] is not None]
    return {
        "seed": trace["spec"]["seed"],
        "success": trace["success"],
        "stages": trace["score"]["stages"],
        "queries": len(rows),
        "stacked_at": stacked,
        "lid_open_at": opened,
        "lid_fell_shut": fell_shut,
        "held_after_lid_open": held,
        "max_tool_tilt_rad": round(max(r["tool_tilt"] for r in rows), 2),
        "read_back_right": [sum(r["read_back"] == r["needed"] for r in read_back), len(read_back)] if read_back else None,
        "ended": trace["ended"],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--istar", default="/var/tmp/istar-ci-target/release/istar")
    ap.add_argument("--seed", type=int, default=500_000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--out", required=True)
    ap.add_argument("weights", nargs="+", help="NAME=FILE")
    a = ap.parse_args()
    if a.seed < 500_000 or a.seed >= 1_000_000:
        ap.error("traces are for choices: use validation seeds (500,000 to 999,999)")
    runs = {}
    for spec in a.weights:
        name, _, path = spec.partition("=")
        eps = []
        for s in range(a.seed, a.seed + a.episodes):
            cmd = [a.istar, "trace", "--weights", path, "--variant", "stack-place-lid-closed", "--seed", str(s), "--json"]
            eps.append(summarise(json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)))
        runs[name] = {"weights": path, "episodes": eps}
    command = "python3 scripts/stack-place-traces.py --out " + a.out + " " + " ".join(a.weights)
    doc = {"command": command, "variant": "stack-place-lid-closed", "seed_range": "validation", "runs": runs}
    with open(a.out + ".json", "w") as f:
        json.dump(doc, f, indent=1)
    md = [
        "# Lid-closed Stack & Place, query by query (validation seeds)",
        "",
        f"Produced by `{command}` (validation seeds {a.seed}..{a.seed + a.episodes - 1}; no test seed).",
        "",
        "Per episode: the query at which the stack was made (the first that needs \"open the lid\"), the",
        "query at which the lid was open (the first that needs the stack put in), whether the lid fell",
        "shut again, what the gripper held after the lid was open, the largest tool tilt, the staged",
        "score and the read-back (queries whose read-back names the subtask the scene needs).",
        "",
    ]
    for name, run in runs.items():
        eps = run["episodes"]
        opened = [e for e in eps if e["lid_open_at"] is not None]
        md += [
            f"## {name} (`{run['weights']}`)",
            "",
            f"- solved {sum(e['success'] for e in eps)} of {len(eps)}; stacked in {sum(e['stacked_at'] is not None for e in eps)}; "
            f"lid opened in {len(opened)}, of which it fell shut again in {sum(e['lid_fell_shut'] for e in opened)}; "
            f"the stack never held after the lid was open in {sum(not any(h != 'the lid' for h in e['held_after_lid_open']) for e in opened)}; "
            f"tool tilt above 0.5 rad in {sum(e['max_tool_tilt_rad'] > 0.5 for e in eps)}",
            "",
            "| seed | success | stages | stacked at | lid open at | fell shut | held after | max tilt (rad) | read-back right |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for e in eps:
            rb = f"{e['read_back_right'][0]}/{e['read_back_right'][1]}" if e["read_back_right"] else "–"
            md.append(
                f"| {e['seed']} | {'yes' if e['success'] else 'no'} | {e['stages']} | {e['stacked_at']} | {e['lid_open_at'] if e['lid_open_at'] is not None else '–'} | "
                f"{'yes' if e['lid_fell_shut'] else ''} | {', '.join(e['held_after_lid_open']) or '–'} | {e['max_tool_tilt_rad']} | {rb} |"
            )
        md.append("")
    with open(a.out + ".md", "w") as f:
        f.write("\n".join(md))


if __name__ == "__main__":
    main()
