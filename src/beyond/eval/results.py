"""Summaries of evaluation records: means with 95 % confidence intervals, ranking, tables.

Pure functions over the per-episode records the runner writes (dicts with ``success``, ``spl``,
``softspl``, ``distance_to_goal``, ``num_steps``, ``num_collisions``, ``episode_index``).

Confidence intervals: the two-sided 95 % **Student t interval of the mean**,
``mean +- t_{0.975, n-1} * s / sqrt(n)`` with ``s`` the sample standard deviation (ddof 1). It is
exact for normal data and the usual choice for means of bounded per-episode scores at the sample
sizes reported here (100-2000 episodes, where t is ~1.96). No resampling, so it is a pure function
of the records. With n = 1 there is no spread to estimate: the interval is reported as ``None``
("degenerate") rather than infinite; with n = 0 the mean is ``None`` too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from beyond.sim.actions import STOP

METRICS = ("success", "spl", "softspl", "distance_to_goal", "num_steps", "num_collisions")
TABLE_METRICS = (("success", "Success"), ("spl", "SPL"), ("softspl", "SoftSPL"),
                 ("distance_to_goal", "Distance to goal"))
CI_METHOD = "Student t 95% interval of the mean (mean +- t_{0.975,n-1} * s / sqrt(n), s with ddof=1)"
CONFIDENCE = 0.95


# ---- Student t quantile (no scipy) --------------------------------------------------------------
def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, eps = 1e-300, 1e-16
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 10000):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < eps:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    ln = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    front = math.exp(ln)
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """P(T <= t) for Student's t with ``df`` degrees of freedom."""
    if df <= 0:
        raise ValueError(f"degrees of freedom must be positive, got {df}")
    tail = 0.5 * _betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


def t_ppf(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t with ``df`` degrees of freedom (closed forms for df 1
    and 2, else bisection on the CDF; relative error about 1e-10)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p}")
    if df == 1:
        return math.tan(math.pi * (p - 0.5))
    if df == 2:
        return (2 * p - 1) / math.sqrt(2 * p * (1 - p))
    if p < 0.5:
        return -t_ppf(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-15 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


# ---- summaries ----------------------------------------------------------------------------------
def mean_ci(values: Iterable[float], confidence: float = CONFIDENCE) -> dict:
    """``{"mean", "ci95", "std", "n"}``: ``ci95`` is the half-width of the Student t interval,
    ``None`` when n < 2 (degenerate: one value says nothing about the spread)."""
    v = [float(x) for x in values]
    n = len(v)
    if n == 0:
        return {"mean": None, "ci95": None, "std": None, "n": 0}
    mean = math.fsum(v) / n
    if n == 1:
        return {"mean": mean, "ci95": None, "std": None, "n": 1}
    std = math.sqrt(math.fsum((x - mean) ** 2 for x in v) / (n - 1))
    half = t_ppf(0.5 + confidence / 2.0, n - 1) * std / math.sqrt(n)
    return {"mean": mean, "ci95": half, "std": std, "n": n}


def summarize(records: Iterable[Mapping], agent: str | None = None, metrics=METRICS) -> dict:
    """Mean and 95 % interval of each metric over the episode records.

    Records are taken in ``episode_index`` order (sums are exact, ``math.fsum``), so the summary
    does not depend on the order episodes finished in.
    """
    recs = sorted(records, key=lambda r: (r.get("episode_index", 0), str(r.get("episode_id", ""))))
    out: dict = {}
    if agent is not None:
        out["agent"] = agent
    n = len(recs)
    out["episodes"] = n
    out["metrics"] = {m: mean_ci(r[m] for r in recs) for m in metrics}
    out["ci_method"] = CI_METHOD
    if n == 1:
        out["note"] = "one episode: the confidence intervals are degenerate (not computed)"
    elif n == 0:
        out["note"] = "no episodes"
    return out


def _metric(summary: Mapping, key: str) -> float:
    v = summary["metrics"][key]["mean"]
    return -math.inf if v is None else v


def leaderboard(summaries) -> list[dict]:
    """Agents ranked by SPL, ties broken by success (then by name, for a stable order); agents
    equal on both share a rank. ``summaries``: a mapping name -> summary or a list of summaries
    with an ``agent`` key."""
    items = _named(summaries)
    order = sorted(items, key=lambda kv: (-_metric(kv[1], "spl"), -_metric(kv[1], "success"), kv[0]))
    out, prev, rank = [], None, 0
    for i, (name, s) in enumerate(order):
        key = (_metric(s, "spl"), _metric(s, "success"))
        if key != prev:
            rank, prev = i + 1, key
        out.append({"rank": rank, "agent": name, "spl": s["metrics"]["spl"]["mean"],
                    "success": s["metrics"]["success"]["mean"], "episodes": s["episodes"]})
    return out


def _named(summaries) -> list[tuple[str, Mapping]]:
    if isinstance(summaries, Mapping):
        return [(str(k), v) for k, v in summaries.items()]
    out = []
    for i, s in enumerate(summaries):
        out.append((str(s.get("agent", f"agent{i}")), s))
    return out


def format_metric(m: Mapping, digits: int = 3) -> str:
    """``"0.612 ± 0.095"``; ``"1.000 ± n/a"`` when the interval is degenerate, ``"—"`` for no data."""
    if m["mean"] is None:
        return "—"
    if m["ci95"] is None:
        return f"{m['mean']:.{digits}f} ± n/a"
    return f"{m['mean']:.{digits}f} ± {m['ci95']:.{digits}f}"


def table_rows(summaries) -> list[list[str]]:
    """The rows of the paper's table (ranked by SPL): Agent, Success, SPL, SoftSPL, Distance to goal."""
    named = dict(_named(summaries))
    rows = []
    for entry in leaderboard(summaries):
        s = named[entry["agent"]]
        rows.append([entry["agent"], *(format_metric(s["metrics"][k]) for k, _ in TABLE_METRICS)])
    return rows


def render_table(summaries, title: str | None = None):
    """A rich ``Table`` in the paper's format (Agent | Success | SPL | SoftSPL | Distance to goal),
    ranked by SPL, each cell ``mean ± 95 % half-width``."""
    from rich.table import Table

    named = _named(summaries)
    counts = sorted({s["episodes"] for _, s in named})
    caption = f"{'/'.join(map(str, counts))} episodes; ± = 95% Student t interval of the mean"
    if any(s["episodes"] == 1 for _, s in named):
        caption += " (n/a: one episode, degenerate)"
    t = Table(title=title, caption=caption)
    t.add_column("Agent")
    for _, label in TABLE_METRICS:
        t.add_column(label, justify="right")
    for row in table_rows(summaries):
        t.add_row(*row)
    return t


def results_json(summaries, **extra) -> dict:
    """The ``--json`` form: per-agent summaries and the ranking, one JSON-serialisable object."""
    named = _named(summaries)
    return {"agents": {k: dict(v) for k, v in named}, "ranking": leaderboard(summaries),
            "ci_method": CI_METHOD, **extra}


# ---- paired comparisons -------------------------------------------------------------------------
COMPARE_METRICS = ("success", "spl", "softspl", "distance_to_goal")


def paired_difference(records: Iterable[Mapping], baseline: Iterable[Mapping], metric: str) -> dict:
    """Mean and 95 % interval of ``metric``(records) - ``metric``(baseline) over the episodes both
    hold (matched by ``episode_key``): the paired comparison, whose interval is narrower than the
    difference of two unpaired intervals when the agents fail on the same hard episodes."""
    base = {r["episode_key"]: float(r[metric]) for r in baseline}
    return mean_ci(float(r[metric]) - base[r["episode_key"]] for r in sorted(records, key=lambda r: r["episode_key"])
                   if r["episode_key"] in base)


def compare(named_records: Mapping[str, list]) -> dict:
    """The first entry of ``named_records`` (name -> episode records) against each of the others,
    on the episodes they all hold: ``{"episodes", "agents": {name: summary}, "differences":
    {name: {metric: mean_ci of name - first}}, "baseline"}``. Records need ``episode_key``
    (results files of format version 2 or later); no shared episode is a ValueError."""
    if len(named_records) < 1:
        raise ValueError("nothing to compare")
    keys = None
    for name, recs in named_records.items():
        missing = [r for r in recs if "episode_key" not in r]
        if missing:
            raise ValueError(f"{name}: records without episode_key (an old results file): cannot pair episodes")
        ks = {r["episode_key"] for r in recs}
        keys = ks if keys is None else keys & ks
    if not keys:
        raise ValueError("the results share no episode: evaluate the agents on the same dataset")
    shared = {name: [r for r in recs if r["episode_key"] in keys] for name, recs in named_records.items()}
    # one record per episode (a file holds each once; two shards of one agent could overlap)
    shared = {name: list({r["episode_key"]: r for r in recs}.values()) for name, recs in shared.items()}
    first = next(iter(shared))
    return {"episodes": len(keys), "baseline": first,
            "agents": {name: summarize(recs, agent=name, metrics=[m for m in METRICS if all(m in r for r in recs)])
                       for name, recs in shared.items()},
            "differences": {name: {m: paired_difference(recs, shared[first], m) for m in COMPARE_METRICS}
                            for name, recs in shared.items() if name != first}}


def format_difference(m: Mapping, digits: int = 3) -> str:
    """``"+0.020 ± 0.031"`` (a signed paired difference)."""
    if m["mean"] is None:
        return "—"
    ci = "n/a" if m["ci95"] is None else f"{m['ci95']:.{digits}f}"
    return f"{m['mean']:+.{digits}f} ± {ci}"


def render_comparison(comparison: Mapping, title: str | None = None):
    """A rich ``Table``: each agent's Success, SPL, SoftSPL and distance to goal on the shared
    episodes, and its paired differences in success and SPL against the first."""
    from rich.table import Table

    base = comparison["baseline"]
    t = Table(title=title, caption=f"{comparison['episodes']} episodes held by every file; ± = 95% Student t "
                                   f"interval; Δ = paired difference against {base}")
    t.add_column("Agent")
    for _, label in TABLE_METRICS:
        t.add_column(label, justify="right")
    t.add_column("Δ Success", justify="right")
    t.add_column("Δ SPL", justify="right")
    for name, s in comparison["agents"].items():
        d = comparison["differences"].get(name)
        t.add_row(name, *(format_metric(s["metrics"][k]) for k, _ in TABLE_METRICS),
                  *((format_difference(d["success"]), format_difference(d["spl"])) if d else ("baseline", "baseline")))
    return t


# ---- why episodes fail ---------------------------------------------------------------------------
def summarize_failures(records: Iterable[Mapping]) -> dict:
    """Counts of the records' ``failure`` entries (``beyond.eval.runner.failure_of``):
    ``{"episodes", "successes", "wrong_stops": {(target, true category): n}, "timeouts": {mode:
    n}, "timeout_collisions": {mode: mean collisions in the last window}, "timeout_sight": {"never
    in view" | "in view, never labelled" | "labelled" | "in view" (an agent without labels): n}
    (over the time-outs that carry the counts), "unrecorded": n}``; the
    true category of a wrong STOP is the one under most of the pixels that fired it ("none": no
    goal category, "?": no pixels recorded). Records of older files without ``failure`` count as
    unrecorded.

    The stop decision as a classifier (``"stop"``): ``stops`` (episodes that ended in STOP),
    ``precision`` (the share of them that succeeded) and, over the records that carry
    ``first_chance``, ``chances`` (episodes in which the ground-truth stop rule saw the target
    within reach at some step), ``recall`` (the share of those that succeeded) and ``missed``
    (those that did not); ``vetoed`` (records with ``vetoed_stops``: episodes in which a stop
    check turned a STOP down, ``vetoed_successes`` of them succeeded); ``end_of_episode``:
    {stop_mode: [STOPs, successes]} of the STOPs an end-of-episode rule called (records with
    ``stop_mode``: "last_step"); ``unconfirmed`` (records with ``unconfirmed_stops``: episodes in
    which a second view did not confirm a STOP, ``unconfirmed_successes`` of them succeeded)."""
    out = {"episodes": 0, "successes": 0, "wrong_stops": {}, "timeouts": {}, "timeout_collisions": {},
           "timeout_sight": {}, "unrecorded": 0}
    collisions: dict[str, list[int]] = {}
    stops = chances = chance_successes = vetoed = vetoed_successes = unconfirmed = unconfirmed_successes = 0
    end_of_episode: dict[str, list[int]] = {}
    for r in records:
        out["episodes"] += 1
        if r.get("stop_mode"):
            tally = end_of_episode.setdefault(str(r["stop_mode"]), [0, 0])
            tally[0] += 1
            tally[1] += bool(r.get("success"))
        if r.get("vetoed_stops"):
            vetoed += 1
            vetoed_successes += bool(r.get("success"))
        if r.get("unconfirmed_stops"):
            unconfirmed += 1
            unconfirmed_successes += bool(r.get("success"))
        ended_in_stop = bool(r.get("actions")) and r["actions"][-1] == STOP
        stops += ended_in_stop
        if "first_chance" in r and r["first_chance"] is not None:
            chances += 1
            chance_successes += bool(r.get("success"))
        if r.get("success"):
            out["successes"] += 1
            continue
        f = r.get("failure")
        if not isinstance(f, Mapping):
            out["unrecorded"] += 1
        elif f.get("kind") == "wrong_stop":
            true = f.get("true") or {}
            key = (str(f.get("target")), max(true, key=true.get) if true else "?")
            out["wrong_stops"][key] = out["wrong_stops"].get(key, 0) + 1
        elif f.get("kind") == "timeout":
            mode = str(f.get("mode"))
            out["timeouts"][mode] = out["timeouts"].get(mode, 0) + 1
            collisions.setdefault(mode, []).append(int(f.get("collisions", 0)))
            if f.get("target_in_view") is not None:
                if not f["target_in_view"]:
                    sight = "never in view"
                elif f.get("target_labelled") is None:
                    sight = "in view"  # an agent without labels of its own
                else:
                    sight = "labelled" if f["target_labelled"] else "in view, never labelled"
                out["timeout_sight"][sight] = out["timeout_sight"].get(sight, 0) + 1
        else:
            out["unrecorded"] += 1
    out["timeout_collisions"] = {m: sum(v) / len(v) for m, v in collisions.items()}
    out["stop"] = {"stops": stops, "precision": out["successes"] / stops if stops else None,
                   "chances": chances, "recall": chance_successes / chances if chances else None,
                   "missed": chances - chance_successes, "vetoed": vetoed, "vetoed_successes": vetoed_successes,
                   "unconfirmed": unconfirmed, "unconfirmed_successes": unconfirmed_successes,
                   "end_of_episode": dict(sorted(end_of_episode.items()))}
    out["wrong_stops"] = dict(sorted(out["wrong_stops"].items(), key=lambda kv: (-kv[1], kv[0])))
    return out
