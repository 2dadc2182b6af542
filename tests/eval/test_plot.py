import json

import imageio.v3 as iio
import numpy as np
import pytest

from beyond.eval.plot import plot_runs, read_metrics


def _run(tmp_path, records):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    return run


def test_curves_are_drawn_and_a_resumed_update_counts_once(tmp_path):
    recs = [{"update": u, "frames": 1000 * u, "val/success": u / 10} for u in range(1, 6)]
    recs.append({"update": 5, "frames": 5000, "val/success": 0.9})  # the same update again after a resume
    run = _run(tmp_path, recs)
    assert [r["update"] for r in read_metrics(run)] == [1, 2, 3, 4, 5] and read_metrics(run)[-1]["val/success"] == 0.9
    img = iio.imread(plot_runs({"a": run}, ["val/success"], tmp_path / "c.png"))
    assert img.shape == (480, 800, 3)
    blue = np.all(np.abs(img.astype(int) - (31, 119, 180)) < 30, axis=2)
    assert blue.sum() > 200  # the line is there
    with pytest.raises(ValueError, match="no 'val/spl'"):
        plot_runs({"a": run}, ["val/spl"], tmp_path / "d.png")
    with pytest.raises(FileNotFoundError):
        read_metrics(tmp_path / "none")


def test_curves_against_simulator_steps(tmp_path):
    recs = [{"update": u, "frames": 100 * u, "sim_steps": 1000 * u, "val/success": u / 10} for u in range(1, 6)]
    run = _run(tmp_path, recs)
    img = iio.imread(plot_runs({"a": run}, ["val/success"], tmp_path / "s.png", x="sim_steps"))
    assert img.shape == (480, 800, 3)
    del recs[2]["sim_steps"]
    other = tmp_path / "b"
    other.mkdir()
    with pytest.raises(ValueError, match="no 'sim_steps'"):
        plot_runs({"a": _run(other, recs)}, ["val/success"], tmp_path / "t.png", x="sim_steps")
