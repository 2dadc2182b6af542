import json

import pytest

from beyond.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_seg_data_then_eval_seg_with_the_shipped_model(tmp_path, capsys):
    out = tmp_path / "val"
    code, text, _ = run(capsys, "seg-data", "--split", "val", "--frames", "8", "--frames-per-scene", "4",
                        "--out", str(out), "--quiet")
    assert code == 0 and "8 frames of 2 val scenes (640x480)" in text
    code, text, _ = run(capsys, "eval-seg", "--data", str(out), "--json", "--quiet")
    assert code == 0
    result = json.loads(text)
    assert result["frames"] == 8 and result["resolution"] == [640, 480] and result["threshold"] == 0.55
    assert 0.0 <= result["miou"] <= 1.0 and len(result["per_category"]) == 21
    # the shipped model is far better than chance even on 8 frames
    assert result["pixel_accuracy"] > 0.8


def test_seg_commands_name_bad_input(tmp_path, capsys):
    code, _, err = run(capsys, "eval-seg", "--data", str(tmp_path), "--quiet")
    assert code == 2 and "meta.json" in err
    code, _, err = run(capsys, "eval-seg", "--data", str(tmp_path), "--weights", str(tmp_path / "none.pt"))
    assert code == 2
    code, _, err = run(capsys, "seg-data", "--split", "val", "--frames", "0", "--out", str(tmp_path / "x"))
    assert code == 2 and "--frames" in err
    code, _, err = run(capsys, "train-seg", "--set", "steps=0", "--out", str(tmp_path / "run"))
    assert code == 2 and "steps" in err


def test_bench_seg_reports_latency(capsys):
    code, text, _ = run(capsys, "bench", "seg", "--quick", "--json")
    assert code == 0
    result = json.loads(text)
    assert result["resolution"] == [640, 480] and result["network_input"] == [160, 120]
    assert result["labels_ms_median"] > result["network_ms_median"] > 0
    assert result["weights"] == "shipped"


def test_eval_perception_switch_names_the_agent(tmp_path, capsys):
    pytest.importorskip("torch")
    code, _, _ = run(capsys, "generate", "--split", "val", "--scenes", "1", "--episodes-per-scene", "1",
                     "--out", str(tmp_path), "--quiet")
    assert code == 0
    code, text, _ = run(capsys, "eval", "--agent", "frontier", "--perception", "learned", "--dataset",
                        str(tmp_path / "val.json.gz"), "--out", str(tmp_path / "eval"), "--json", "--quiet",
                        "--set", "sensor.width=320", "--set", "sensor.height=240")
    assert code == 0
    summary = json.loads(text)
    assert (tmp_path / "eval" / "frontier+learned.jsonl").is_file()
    header = json.loads((tmp_path / "eval" / "frontier+learned.jsonl").read_text().splitlines()[0])
    assert header["agent"] == "frontier+learned"
    assert "frontier+learned" in json.dumps(summary)
