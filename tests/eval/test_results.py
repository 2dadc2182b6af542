import io
import json
import math
import random

import pytest
from rich.console import Console

from beyond.eval.results import (format_metric, leaderboard, mean_ci, render_table, results_json, summarize,
                                 t_cdf, t_ppf)


def rec(i, success, spl, softspl=None, dtg=1.0, steps=10, collisions=0):
    return {"episode_index": i, "episode_id": str(i), "success": success, "spl": spl,
            "softspl": spl if softspl is None else softspl, "distance_to_goal": dtg,
            "num_steps": steps, "num_collisions": collisions}


@pytest.mark.parametrize("df,expected", [
    (1, 12.706204736174707), (2, 4.302652729749464), (3, 3.182446305284263), (4, 2.7764451051977987),
    (9, 2.2621571627409915), (29, 2.045229642132703), (1000, 1.9623390808264078),
])
def test_student_t_quantiles(df, expected):
    assert t_ppf(0.975, df) == pytest.approx(expected, rel=1e-9)
    assert t_ppf(0.025, df) == pytest.approx(-expected, rel=1e-9)
    assert t_cdf(expected, df) == pytest.approx(0.975, abs=1e-10)


def test_mean_ci_hand_computed():
    # [1, 0, 1, 0]: mean 0.5, s = sqrt(1/3), half-width = t_{0.975,3} * s / 2
    m = mean_ci([1, 0, 1, 0])
    assert m["mean"] == 0.5 and m["n"] == 4
    assert m["std"] == pytest.approx(math.sqrt(1 / 3))
    assert m["ci95"] == pytest.approx(3.182446305284263 * math.sqrt(1 / 3) / 2)
    # [2, 4, 6]: mean 4, s = 2, half-width = 4.302652729749464 * 2 / sqrt(3)
    m = mean_ci([2.0, 4.0, 6.0])
    assert m["mean"] == 4.0 and m["std"] == pytest.approx(2.0)
    assert m["ci95"] == pytest.approx(4.302652729749464 * 2 / math.sqrt(3))
    # constant values: zero width
    assert mean_ci([0.3, 0.3])["ci95"] == 0.0


def test_summarize_means_and_intervals():
    records = [rec(0, 1.0, 0.8, 0.9, 0.05, 20, 1), rec(1, 0.0, 0.0, 0.3, 4.0, 500, 7),
               rec(2, 1.0, 0.5, 0.6, 0.08, 40, 0)]
    s = summarize(records, agent="x")
    assert s["agent"] == "x" and s["episodes"] == 3
    m = s["metrics"]
    assert m["success"]["mean"] == pytest.approx(2 / 3)
    assert m["spl"]["mean"] == pytest.approx(1.3 / 3)
    assert m["softspl"]["mean"] == pytest.approx(0.6)
    assert m["distance_to_goal"]["mean"] == pytest.approx(4.13 / 3)
    assert m["num_steps"]["mean"] == pytest.approx(560 / 3)
    assert m["num_collisions"]["mean"] == pytest.approx(8 / 3)
    # SoftSPL [0.9, 0.3, 0.6]: s = 0.3, half-width t_{0.975,2} * 0.3 / sqrt(3)
    assert m["softspl"]["ci95"] == pytest.approx(4.302652729749464 * 0.3 / math.sqrt(3))
    assert "Student t" in s["ci_method"]


def test_summary_does_not_depend_on_record_order():
    rng = random.Random(3)
    records = [rec(i, float(rng.random() < 0.4), rng.random() * 0.7, dtg=rng.random() * 9) for i in range(40)]
    shuffled = records[:]
    rng.shuffle(shuffled)
    assert summarize(shuffled) == summarize(records)


def test_one_and_zero_episodes_are_degenerate_not_errors():
    s = summarize([rec(0, 1.0, 0.7)])
    assert s["episodes"] == 1 and s["metrics"]["spl"] == {"mean": 0.7, "ci95": None, "std": None, "n": 1}
    assert "degenerate" in s["note"]
    assert format_metric(s["metrics"]["spl"]) == "0.700 ± n/a"
    empty = summarize([])
    assert empty["episodes"] == 0 and empty["metrics"]["success"]["mean"] is None
    assert format_metric(empty["metrics"]["success"]) == "—"
    assert leaderboard({"a": empty, "b": s})[0]["agent"] == "b"


def test_format_metric():
    assert format_metric({"mean": 0.61234, "ci95": 0.0951}) == "0.612 ± 0.095"
    assert format_metric({"mean": 10.18, "ci95": 1.0}, digits=2) == "10.18 ± 1.00"


def test_leaderboard_ranks_by_spl_then_success():
    a = summarize([rec(0, 1.0, 0.30), rec(1, 0.0, 0.0)], agent="a")  # SPL 0.15, success 0.5
    b = summarize([rec(0, 0.0, 0.0), rec(1, 0.0, 0.40)], agent="b")  # SPL 0.20, success 0
    c = summarize([rec(0, 0.0, 0.30), rec(1, 0.0, 0.0)], agent="c")  # SPL 0.15, success 0
    d = summarize([rec(0, 0.0, 0.0), rec(1, 1.0, 0.30)], agent="d")  # same as a, other episodes
    ranking = leaderboard([c, a, b, d])
    assert [r["agent"] for r in ranking] == ["b", "a", "d", "c"]
    assert [r["rank"] for r in ranking] == [1, 2, 2, 4]
    assert ranking[0]["spl"] == pytest.approx(0.2) and ranking[1]["success"] == 0.5
    # a mapping works the same
    assert [r["agent"] for r in leaderboard({"c": c, "a": a, "b": b})] == ["b", "a", "c"]


def test_render_table_paper_format():
    good = summarize([rec(0, 1.0, 0.9, 0.95, 0.05), rec(1, 1.0, 0.7, 0.8, 0.07)], agent="oracle")
    bad = summarize([rec(0, 0.0, 0.0, 0.1, 5.0), rec(1, 0.0, 0.0, 0.2, 7.0)], agent="random")
    buf = io.StringIO()
    Console(file=buf, width=140, color_system=None).print(render_table({"random": bad, "oracle": good}, title="T"))
    text = buf.getvalue()
    header = next(line for line in text.splitlines() if "Agent" in line)
    cols = [c.strip() for c in header.strip("┃│ ").split("┃")]
    assert cols == ["Agent", "Success", "SPL", "SoftSPL", "Distance to goal"]
    rows = [line for line in text.splitlines() if "oracle" in line or "random" in line]
    assert "oracle" in rows[0] and "random" in rows[1]  # ranked by SPL
    half = 12.706204736174707 * math.sqrt(0.02) / math.sqrt(2)  # SPL [0.9, 0.7]: s = sqrt(0.02)
    assert f"0.800 ± {half:.3f}" in rows[0]
    assert "1.000 ± 0.000" in rows[0] and "6.000 ± 12.706" in rows[1]
    assert "95%" in text


def test_results_json_is_serialisable():
    s = summarize([rec(0, 1.0, 0.5)], agent="oracle")
    r = summarize([rec(0, 0.0, 0.0), rec(1, 0.0, 0.0)], agent="random")
    obj = json.loads(json.dumps(results_json({"oracle": s, "random": r}, episodes=2)))
    assert [e["agent"] for e in obj["ranking"]] == ["oracle", "random"]
    assert obj["agents"]["oracle"]["metrics"]["spl"]["mean"] == 0.5
    assert obj["agents"]["oracle"]["metrics"]["spl"]["ci95"] is None
    assert obj["episodes"] == 2 and "Student t" in obj["ci_method"]


def test_paired_difference_hand_computed():
    from beyond.eval.results import compare, paired_difference

    base = [{"episode_key": k, "spl": v, "success": 1.0, "softspl": v, "distance_to_goal": 0.0}
            for k, v in zip("abcd", (0.5, 0.2, 0.9, 0.4))]
    other = [{"episode_key": k, "spl": v, "success": s, "softspl": v, "distance_to_goal": 1.0}
             for k, v, s in zip("dcbe", (0.6, 0.8, 0.5, 0.0), (1.0, 1.0, 0.0, 0.0))]  # e: not in base
    d = paired_difference(other, base, "spl")
    diffs = [0.2, -0.1, 0.3]  # d, c, b
    mean = sum(diffs) / 3
    std = math.sqrt(sum((x - mean) ** 2 for x in diffs) / 2)
    t = 4.302652729911275  # t_{0.975, 2}
    assert d["n"] == 3 and math.isclose(d["mean"], mean) and math.isclose(d["ci95"], t * std / math.sqrt(3))
    c = compare({"base": base, "other": other})
    assert c["episodes"] == 3 and c["baseline"] == "base"
    assert c["agents"]["base"]["episodes"] == 3  # only the shared episodes
    assert math.isclose(c["differences"]["other"]["success"]["mean"], -1 / 3)
    with pytest.raises(ValueError, match="share no episode"):
        compare({"base": base[:1], "other": other[:1]})
    with pytest.raises(ValueError, match="episode_key"):
        compare({"base": [{"spl": 1.0}]})
