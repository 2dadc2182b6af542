import json

import pytest

from beyond.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_seg_data_then_eval_seg_with_the_shipped_model(tmp_path, capsys, one_torch_thread):
    out = tmp_path / "val"
    code, text, _ = run(capsys, "seg-data", "--split", "val", "--frames", "8", "--frames-per-scene", "4",
                        "--out", str(out), "--quiet")
    assert code == 0 and "8 frames of 2 val scenes (640x480)" in text
    code, text, _ = run(capsys, "eval-seg", "--data", str(out), "--json", "--quiet")
    assert code == 0
    result = json.loads(text)
    assert result["frames"] == 8 and result["resolution"] == [640, 480] and result["threshold"] == 0.55
    assert len(result["per_category"]) == 21
    # the shipped model is far better than chance even on 8 frames: labelling everything background
    # would score mIoU 0 and a pixel accuracy of the background share (0.746 here; the model 0.949,
    # mIoU 0.632 over 12 categories when written)
    background = 1.0 - sum(row["pixels"] for row in result["per_category"])
    assert result["pixel_accuracy"] > background + 0.1
    assert result["miou"] > 0.4
    # the confusion matrix comes along (rows: truth), and the stop decision per frame with --stop
    conf = result["confusion"]
    assert len(conf) == 22 and all(len(row) == 22 for row in conf)
    code, text, _ = run(capsys, "eval-seg", "--data", str(out), "--json", "--quiet", "--stop")
    stop = json.loads(text)["stop"]
    wrong = json.loads(text)["wrong_stops"]
    assert stop["chances"] > 0 and stop["right"] <= min(stop["fired"], stop["chances"])
    assert stop["fired"] - stop["right"] == sum(w["frames"] for w in wrong)
    # by distance band: every true goal-category pixel in one band, recalls within [0, 1]
    for d in (result["by_distance"], json.loads(text)["by_distance"]):
        assert d["bands"][0][0] == 0.5 and d["bands"][-1][1] == 5.0
        assert sum(map(sum, d["pixels"].values())) == sum(map(sum, conf[1:]))
        assert all(r is None or 0.0 <= r <= 1.0 for rs in d["recall"].values() for r in rs)


def test_top_confusions_name_what_a_category_is_taken_for():
    import numpy as np

    from beyond.perception.seg_eval import top_confusions

    conf = np.zeros((22, 22), np.int64)
    conf[8, 8], conf[8, 9], conf[8, 0] = 70, 20, 10  # chest_of_drawers: 20 % plant, 10 % none
    conf[1, 1] = 5  # chair: always right
    out = top_confusions(conf, k=2)
    assert set(out) == {"chair", "chest_of_drawers"}
    assert out["chest_of_drawers"] == [("plant", 0.2), ("none", 0.1)]
    assert all(share == 0.0 for _, share in out["chair"])
    conf[0, 9] = 30  # 30 none pixels labelled plant: with plant's 20 right... its labels' false positives
    conf[9, 9] = 20
    by_label = top_confusions(conf, k=1, labelled=True)
    assert by_label["plant"] == [("none", 30 / 70)] and by_label["chest_of_drawers"] == [("none", 0.0)]


def test_seg_commands_name_bad_input(tmp_path, capsys):
    code, _, err = run(capsys, "eval-seg", "--data", str(tmp_path), "--quiet")
    assert code == 2 and "meta.json" in err
    code, _, err = run(capsys, "eval-seg", "--data", str(tmp_path), "--weights", str(tmp_path / "none.pt"))
    assert code == 2
    code, _, err = run(capsys, "seg-data", "--split", "val", "--frames", "0", "--out", str(tmp_path / "x"))
    assert code == 2 and "--frames" in err
    code, _, err = run(capsys, "train-seg", "--set", "steps=0", "--out", str(tmp_path / "run"))
    assert code == 2 and "steps" in err
    code, _, err = run(capsys, "hard-frames", "--dataset", str(tmp_path / "none.json.gz"), "--out",
                       str(tmp_path / "hard"), "--max-per-episode", "0")
    assert code == 2 and "max_per_episode" in err
    code, _, err = run(capsys, "hard-frames", "--dataset", str(tmp_path / "none.json.gz"), "--out",
                       str(tmp_path / "hard"))
    assert code == 2 and "none.json.gz" in err
    code, _, err = run(capsys, "train-seg", "--set", "hard_fraction=1.5", "--out", str(tmp_path / "run"))
    assert code == 2 and "hard_fraction" in err


def test_bench_seg_reports_latency(capsys):
    code, text, _ = run(capsys, "bench", "seg", "--quick", "--json")
    assert code == 0
    result = json.loads(text)
    assert result["resolution"] == [640, 480] and result["network_input"] == [160, 120]
    # (no timing comparison: the machine may be loaded; the figures are benchmarks, not tests)
    assert result["labels_ms_median"] > 0 and result["network_ms_median"] > 0
    assert result["weights"] == "shipped"


def test_eval_perception_switch_runs_a_learned_episode(tmp_path, capsys, one_torch_thread):
    code, _, _ = run(capsys, "generate", "--split", "val", "--scenes", "1", "--episodes-per-scene", "1",
                     "--out", str(tmp_path), "--quiet")
    assert code == 0
    # small frames and at most 60 steps: the learned episode stays cheap
    code, text, _ = run(capsys, "eval", "--agent", "frontier", "--perception", "learned", "--dataset",
                        str(tmp_path / "val.json.gz"), "--out", str(tmp_path / "eval"), "--json", "--quiet",
                        "--set", "sensor.width=320", "--set", "sensor.height=240", "--set", "task.max_steps=60")
    assert code == 0
    summary = json.loads(text)
    lines = (tmp_path / "eval" / "frontier+learned.jsonl").read_text().splitlines()
    assert len(lines) == 2  # the header and the one episode
    header, rec = (json.loads(line) for line in lines)
    assert header["agent"] == "frontier+learned"
    assert header["env"]["sensor"]["width"] == 320 and header["env"]["task"]["max_steps"] == 60
    # the episode really ran: steps taken, valid action ids, metrics in range
    assert rec["kind"] == "episode" and rec["episode_index"] == 0
    assert 0 < rec["num_steps"] == len(rec["actions"]) <= 60
    assert all(isinstance(a, int) and 0 <= a <= 5 for a in rec["actions"])  # STOP..LOOK_DOWN
    # it ended by STOP or at the step limit
    assert rec["actions"][-1] == 0 or rec["num_steps"] == 60
    assert rec["success"] in (0.0, 1.0) and (rec["success"] == 0.0 or rec["actions"][-1] == 0)
    assert 0.0 <= rec["spl"] <= rec["success"] and 0.0 <= rec["softspl"] <= 1.0
    assert rec["distance_to_goal"] >= 0.0 and 0 <= rec["num_collisions"] <= rec["num_steps"]
    agent = summary["agents"]["frontier+learned"]
    assert agent["episodes"] == 1 and agent["evaluated"] == 1
    for m in ("success", "spl", "softspl"):
        assert agent["metrics"][m]["mean"] == pytest.approx(rec[m])


def test_stop_check_data_then_train_stop_check(tmp_path, capsys, one_torch_thread):
    out = tmp_path / "samples"
    argv = ("stop-check-data", "--split", "val", "--scenes", "2", "--frames-per-scene", "6", "--scenes-per-shard", "1",
            "--out", str(out), "--quiet")
    code, text, _ = run(capsys, *argv)
    assert code == 0 and "of 2 val scenes" in text
    meta = json.loads((out / "meta.json").read_text())
    n = int(text.split()[0])
    assert n > 0 and sum(s["samples"] for s in meta["shards"].values()) == n and len(meta["shards"]) == 2
    assert run(capsys, *argv)[1] == text  # a rerun finds every shard done
    code, _, err = run(capsys, *argv[:-3], "--seed", "12", "--out", str(out), "--quiet")
    assert code == 2 and "another config" in err
    model = tmp_path / "check.pt"
    code, text, _ = run(capsys, "train-stop-check", "--train", str(out), "--val", str(out), "--out", str(model),
                        "--epochs", "1", "--batch-size", "4", "--quiet")
    assert code == 0
    figures = json.loads(text)
    assert figures["samples"] == n and 0.0 <= figures["kept_right"] <= 1.0
    from beyond.perception.stop_check import load_check_weights

    _, card = load_check_weights(model)
    assert card["threshold"] == figures["threshold"] and card["train_samples"] == n
    code, _, err = run(capsys, "train-stop-check", "--train", str(tmp_path / "none"), "--val", str(out),
                       "--out", str(model), "--quiet")
    assert code == 2 and "none" in err
    code, _, err = run(capsys, "train-stop-check", "--train", str(out), "--val", str(out), "--out", str(model),
                       "--keep-rate", "0", "--quiet")
    assert code == 2 and "keep_rate" in err
