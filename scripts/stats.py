"""Interval arithmetic shared by the report scripts (paired.py, structure.py), the same as
`istar eval`'s (core/src/train/eval.rs): Wilson intervals of a rate and t-intervals over
training seeds."""
import math
from statistics import NormalDist


def z_of(level):
    """The two-sided normal quantile of a confidence level (1.96 for 0.95)."""
    return NormalDist().inv_cdf(0.5 + level / 2)


Z95 = z_of(0.95)

# Student's t quantiles of a two-sided 95% interval for 1..10 degrees of freedom, as eval.rs's
# `t95` holds them.
T95 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228]


def t95(df):
    """Student's t quantile of a two-sided 95% interval with `df` degrees of freedom (eval.rs's `t95`)."""
    if df <= 0:
        return math.inf
    if df <= 10:
        return T95[df - 1]
    if df <= 20:
        return 2.145 - (df - 11) * (2.145 - 2.086) / 9
    if df <= 30:
        return 2.080 - (df - 21) * (2.080 - 2.042) / 9
    return 1.96


def wilson(k, n, z=Z95):
    """The Wilson interval (lo, hi) of k successes in n at the normal quantile z."""
    if n == 0:
        return (0.0, 0.0)
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (centre - half, centre + half)


def over_seeds(values):
    """Mean over training seeds with its 95% t-interval (lo and hi None with fewer than two)."""
    n = len(values)
    if n == 0:
        return None
    mean = sum(values) / n
    if n < 2:
        return {"mean": mean, "lo": None, "hi": None, "seeds": n}
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    half = t95(n - 1) * sd / math.sqrt(n)
    return {"mean": mean, "lo": mean - half, "hi": mean + half, "seeds": n}


def pct(x):
    """A rate as the reports print it: percent with one decimal, "–" where there is none."""
    return "–" if x is None else f"{100 * x:.1f}"


def interval(s):
    """A rate over seeds (`over_seeds`) as the tables show it: its t-interval clipped to [0, 100]."""
    if s is None:
        return "–"
    if s["lo"] is None:
        return f"{pct(s['mean'])} (1 seed)"
    return f"{pct(s['mean'])} [{pct(max(0.0, s['lo']))}, {pct(min(1.0, s['hi']))}]"


def signed(s):
    """A difference over seeds in points, signed, with its interval."""
    if s is None:
        return "–"
    if s["lo"] is None:
        return f"{100 * s['mean']:+.1f} (1 seed)"
    return f"{100 * s['mean']:+.1f} [{100 * s['lo']:+.1f}, {100 * s['hi']:+.1f}]"


def separated(a, b):
    """A's place against B from two rates over seeds: "ahead", "behind", "not separated", or why
    there is no call ("not measured", "not separated (one seed)")."""
    if not a or not b:
        return "not measured"
    if a["lo"] is None or b["lo"] is None:
        return "not separated (one seed)"
    if a["lo"] > b["hi"]:
        return "ahead"
    if a["hi"] < b["lo"]:
        return "behind"
    return "not separated"
