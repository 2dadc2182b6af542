import io

from beyond.console import announce_compilation, kernels_compiled, print_table
from beyond.eval.results import render_table, summarize


def _records(success):
    return [{"success": s, "spl": 0.5 * s, "softspl": 0.6, "distance_to_goal": 1.25, "num_steps": 100,
             "num_collisions": 2} for s in success]


def test_tables_keep_agent_and_column_names_whole_in_a_narrow_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "50")
    summaries = {name: summarize(_records([1.0, 0.0, 1.0]), agent=name)
                 for name in ("frontier+learned", "beyond-polar+learned")}
    out = io.StringIO()
    print_table(render_table(summaries, title="ObjectNav"), file=out)
    text = out.getvalue()
    for word in ("frontier+learned", "beyond-polar+learned", "Distance to goal", "SoftSPL", "0.667"):
        assert word in text, text
    assert max(len(line) for line in text.splitlines()) > 50  # printed at its natural width


def test_the_first_run_says_it_compiles(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert not kernels_compiled()
    err = io.StringIO()
    assert announce_compilation(err) and "compiling" in err.getvalue()
    (tmp_path / "sim_0123").mkdir()
    (tmp_path / "sim_0123" / "renderer._render_general-970.py311.nbi").write_bytes(b"")
    err = io.StringIO()
    assert kernels_compiled() and not announce_compilation(err) and err.getvalue() == ""
