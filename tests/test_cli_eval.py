import gzip
import json

import imageio.v3 as iio
import pytest

from beyond.cli import main
from beyond.eval.video import frame_size
from beyond.sim.config import EpisodeConfig
from beyond.sim.episodes import generate_dataset

SMALL = ["--set", "sensor.width=64", "--set", "sensor.height=48"]


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    ds = generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=3), progress=False)
    return str(ds.save(tmp_path_factory.mktemp("data") / "val.json.gz"))


def test_eval_two_agents_json_and_table(dataset_file, tmp_path, capsys):
    out = tmp_path / "runs"
    code, text, _ = run(capsys, "eval", "--agent", "random", "--agent", "oracle", "--dataset", dataset_file,
                        "--out", out, "--json", "--quiet", *SMALL)
    assert code == 0
    obj = json.loads(text)
    assert [e["agent"] for e in obj["ranking"]] == ["oracle", "random"]
    assert obj["ranking"][0]["rank"] == 1 and obj["episodes"] == 3
    o = obj["agents"]["oracle"]
    assert o["episodes"] == 3 and o["metrics"]["success"]["mean"] == 1.0 and o["evaluated"] == 3
    assert o["metrics"]["spl"]["ci95"] > 0
    for name in ("random", "oracle"):
        lines = (out / f"{name}.jsonl").read_text().splitlines()
        assert len(lines) == 4 and json.loads(lines[0])["agent"] == name
        assert json.loads(lines[0])["dataset"]["path"].endswith("val.json.gz")
    # the same call again resumes: nothing evaluated, same figures, printed as the paper's table
    code, text, _ = run(capsys, "eval", "--agent", "oracle", "--agent", "random", "--dataset", dataset_file,
                        "--out", out, "--quiet", *SMALL)
    assert code == 0
    lines = text.splitlines()
    header = next(line for line in lines if "Agent" in line)
    for col in ("Success", "SPL", "SoftSPL", "Distance to goal"):
        assert col in header
    oracle_row = next(i for i, line in enumerate(lines) if line.startswith("│ oracle"))
    random_row = next(i for i, line in enumerate(lines) if line.startswith("│ random"))
    assert oracle_row < random_row
    assert "1.000 ± 0.000" in lines[oracle_row]
    spl = o["metrics"]["spl"]
    assert f"{spl['mean']:.3f} ± {spl['ci95']:.3f}" in lines[oracle_row]
    assert "0 evaluated, 3 resumed" in text


def test_eval_generated_episodes_and_show(tmp_path, capsys):
    out = tmp_path / "runs"
    argv = ["eval", "--agent", "oracle", "--split", "val", "--episodes", "2", "--out", out, "--json", "--quiet",
            "--set", "episodes.episodes_per_scene=2", *SMALL]
    code, text, err = run(capsys, *argv)
    assert code == 0, err
    assert json.loads(text)["agents"]["oracle"]["episodes"] == 2
    results = out / "oracle.jsonl"
    header = json.loads(results.read_text().splitlines()[0])
    assert header["dataset"]["path"] is None and header["dataset"]["split"] == "val"
    assert header["dataset"]["generated"]["episodes_per_scene"] == 2
    record = json.loads(results.read_text().splitlines()[2])

    # show regenerates the episodes from the header and replays the recorded actions
    shown = tmp_path / "show"
    code, text, err = run(capsys, "show", results, "--episode", record["episode_id"], "--out", shown, "--every", "4")
    assert code == 0, err
    obj = json.loads(text)
    n = record["num_steps"]
    expected = sorted({f"frame_{t:04d}.png" for t in [*range(0, n + 1, 4), n]})
    assert sorted(obj["frames"]) == expected
    assert sorted(p.name for p in shown.glob("frame_*.png")) == expected
    frame = iio.imread(shown / expected[-1])
    assert frame.shape[:2] == frame_size()
    assert iio.imread(shown / "trajectory.png").ndim == 3
    assert obj["metrics"]["spl"] == record["spl"] and obj["metrics"]["num_steps"] == n

    # a record the simulator cannot reproduce is reported as such
    lines = results.read_text().splitlines()
    tampered = json.loads(lines[2])
    tampered["actions"] = [3] * (len(tampered["actions"]) - 1) + [0]
    lines[2] = json.dumps(tampered)
    results.write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, "show", results, "--episode", record["episode_id"], "--out", tmp_path / "s2")
    assert code == 2 and "replay of episode" in err and "the record 3" in err

    code, _, err = run(capsys, "show", results, "--episode", "no-such", "--out", tmp_path / "s3")
    assert code == 2 and "no episode 'no-such'" in err


def test_eval_shards_and_video(dataset_file, tmp_path, capsys):
    out = tmp_path / "runs"
    code, text, _ = run(capsys, "eval", "--agent", "oracle", "--dataset", dataset_file, "--out", out,
                        "--shard", "1/2", "--video", tmp_path / "video", "--json", "--quiet", *SMALL)
    assert code == 0
    recs = [json.loads(x) for x in (out / "oracle.shard-1-of-2.jsonl").read_text().splitlines()[1:]]
    assert [r["episode_index"] for r in recs] == [1]
    assert json.loads(text)["shard"] == [1, 2]
    frames = list(iio.imiter(tmp_path / "video" / "oracle" / f"{recs[0]['episode_id']}.mp4"))
    assert len(frames) == recs[0]["num_steps"] + 1 + 8  # the end card: 1 s at 8 frames/s


@pytest.mark.parametrize("extra,message", [
    (["--agent", "walker"], "unknown agent 'walker'; expected one of random, oracle, frontier, frontier-oracle, ddppo, beyond, beyond-polar"),
    (["--agent", "oracle", "--shard", "2/2"], "shard"),
    (["--agent", "oracle", "--agent", "oracle"], "twice"),
    (["--agent", "oracle", "--workers", "0"], "workers"),
    (["--agent", "oracle", "--split", "test"], "split 'val', not 'test'"),
])
def test_eval_errors_exit_2(dataset_file, tmp_path, capsys, extra, message):
    code, _, err = run(capsys, "eval", "--dataset", dataset_file, "--out", tmp_path, "--quiet", *extra, *SMALL)
    assert code == 2 and message in err


def test_eval_bad_dataset_and_resume_mismatch(dataset_file, tmp_path, capsys):
    bad = tmp_path / "bad.json.gz"
    with gzip.open(bad, "wt") as f:
        json.dump({"episodes": [{"scene_id": "x"}], "goals_by_category": {}}, f)
    code, _, err = run(capsys, "eval", "--agent", "oracle", "--dataset", bad, "--out", tmp_path, "--quiet", *SMALL)
    assert code == 2 and "malformed episode" in err
    (tmp_path / "plain.json.gz").write_text("not gzip")
    code, _, err = run(capsys, "eval", "--agent", "oracle", "--dataset", tmp_path / "plain.json.gz",
                       "--out", tmp_path, "--quiet", *SMALL)
    assert code == 2 and "not a readable json.gz" in err

    out = tmp_path / "runs"
    base = ["eval", "--agent", "random", "--dataset", dataset_file, "--out", out, "--quiet", "--json"]
    assert run(capsys, *base, *SMALL)[0] == 0
    code, _, err = run(capsys, *base, *SMALL, "--set", "task.max_steps=50")
    assert code == 2 and "config" in err and "max_steps" in err
    code, _, err = run(capsys, *base, "--set", "sensor.width=32", "--set", "sensor.height=48")
    assert code == 2 and "resolution" in err
    code, _, err = run(capsys, *base, *SMALL, "--seed", "9")
    assert code == 2 and "seed" in err


def test_video_after_a_finished_evaluation_replays_the_resumed_episodes(dataset_file, tmp_path, capsys):
    """The README's order: evaluate, then ask for videos with the same --out. The results are
    resumed, and every episode still gets its video, from an exact replay."""
    out, video = tmp_path / "runs", tmp_path / "video"
    base = ["eval", "--agent", "oracle", "--dataset", dataset_file, "--out", out, "--json", "--quiet", *SMALL]
    assert run(capsys, *base)[0] == 0
    before = (out / "oracle.jsonl").read_text()
    code, text, _ = run(capsys, *base, "--video", video)
    assert code == 0
    summary = json.loads(text)["agents"]["oracle"]
    assert summary["evaluated"] == 0 and summary["skipped"] == 3 and summary["replayed"] == 3
    assert (out / "oracle.jsonl").read_text() == before  # nothing appended
    recs = [json.loads(x) for x in before.splitlines()[1:]]
    for r in recs:
        assert (video / "oracle" / f"{r['episode_id']}.mp4").is_file()
    # Videos already there are not made again.
    code, text, _ = run(capsys, *base, "--video", video)
    assert code == 0 and json.loads(text)["agents"]["oracle"]["replayed"] == 0
    # A record the replay does not reproduce is an error that names the episode.
    (video / "oracle" / f"{recs[1]['episode_id']}.mp4").unlink()
    lines = before.splitlines()
    tampered = json.loads(lines[2])
    tampered["actions"] = tampered["actions"][:-1] + [3]
    lines[2] = json.dumps(tampered)
    (out / "oracle.jsonl").write_text("\n".join(lines) + "\n")
    code, _, err = run(capsys, *base, "--video", video)
    assert code == 2 and f"replay of episode {recs[1]['episode_id']}" in err and "actions differ" in err


def test_eval_says_when_the_dataset_is_smaller_or_empty(dataset_file, tmp_path, capsys):
    code, text, err = run(capsys, "eval", "--agent", "random", "--dataset", dataset_file, "--out", tmp_path / "r",
                          "--episodes", "10", "--json", "--quiet", *SMALL)
    assert code == 0 and "holds 3 episodes, fewer than --episodes 10" in err
    assert json.loads(text)["agents"]["random"]["evaluated"] == 3
    empty = tmp_path / "empty.json.gz"
    with gzip.open(empty, "wt") as f:
        json.dump({"episodes": [], "goals_by_category": {}}, f)
    code, _, err = run(capsys, "eval", "--agent", "random", "--dataset", empty, "--out", tmp_path / "e", "--quiet")
    assert code == 2 and "holds no episodes" in err


@pytest.mark.parametrize("flag", ["--scenes", "--episodes-per-scene"])
def test_generate_rejects_zero_instead_of_using_the_default(tmp_path, capsys, flag):
    code, _, err = run(capsys, "generate", "--split", "val", flag, "0", "--out", tmp_path, "--quiet")
    assert code == 2 and f"{flag} must be >= 1, got 0" in err
    assert not (tmp_path / "val.json.gz").exists()


def test_agent_options_come_from_the_config_and_the_flags_override_them(tmp_path, capsys):
    from beyond.cli import _agent_config, build_parser

    def config(*argv):
        return _agent_config(build_parser().parse_args(["eval", "--agent", "frontier", *argv]))

    assert (config().perception.kind, config().local_planner.kind) == ("gt", "default")  # configs/objectnav.yaml
    c = config("--set", "agent.local_planner.kind=learned", "--set", "sensor.width=64")
    assert c.local_planner.kind == "learned" and c.perception.kind == "gt"
    flagged = config("--set", "agent.local_planner.kind=learned", "--local-planner", "greedy")
    assert flagged.local_planner.kind == "greedy"
    assert config("--set", "agent.global_policy.weights=prior").global_policy.weights == "prior"
    cfg = tmp_path / "c.yaml"
    cfg.write_text("env: {}\nagent:\n  perception:\n    kind: learned\n  decision_interval: 4\n")
    from_file = config("--config", str(cfg))
    assert from_file.perception.kind == "learned" and from_file.decision_interval == 4
    code, _, err = run(capsys, "eval", "--agent", "frontier", "--episodes", "1", "--out", tmp_path,
                       "--set", "agent.local_planner.kind=fast", "--quiet")
    assert code == 2 and "agent.local_planner.kind must be one of default, greedy, learned, got 'fast'" in err
    code, _, err = run(capsys, "eval", "--agent", "beyond", "--episodes", "1", "--out", tmp_path,
                       "--set", f"agent.global_policy.weights={tmp_path / 'none.pt'}", "--quiet")
    assert code == 2 and "agent.global_policy.weights" in err and "none.pt does not exist" in err
    assert not list(tmp_path.glob("*.jsonl"))  # nothing started


def test_compare_pairs_agents_on_shared_episodes_and_pools_datasets(tmp_path, capsys, dataset_file):
    out = tmp_path / "runs"
    for agent in ("oracle", "random"):
        code, _, err = run(capsys, "eval", "--agent", agent, "--dataset", dataset_file, "--out", out, "--quiet", *SMALL)
        assert code == 0, err
    code, text, err = run(capsys, "compare", out / "oracle.jsonl", out / "random.jsonl", "--json")
    assert code == 0, err
    c = json.loads(text)
    assert c["episodes"] == 3 and c["baseline"] == "oracle"
    assert c["differences"]["random"]["success"]["mean"] == pytest.approx(-1.0)  # the oracle succeeds, random never
    # one agent's files of two datasets pool into one entry; a file twice is refused
    other = tmp_path / "other.json.gz"
    generate_dataset(EpisodeConfig(split="val", num_scenes=1, first_scene=1, episodes_per_scene=2),
                     progress=False).save(other)
    for agent in ("oracle", "random"):
        code, _, err = run(capsys, "eval", "--agent", agent, "--dataset", other, "--out", tmp_path / "r2", "--quiet",
                           *SMALL)
        assert code == 0, err
    pooled = [f"{out / a}.jsonl,{tmp_path / 'r2' / a}.jsonl" for a in ("oracle", "random")]
    code, text, err = run(capsys, "compare", *pooled, "--json")
    assert code == 0, err
    assert json.loads(text)["episodes"] == 5
    code, _, err = run(capsys, "compare", f"{out / 'oracle.jsonl'},{out / 'oracle.jsonl'}", out / "random.jsonl")
    assert code == 2 and "holds an episode twice" in err
    code, _, err = run(capsys, "compare", f"{out / 'oracle.jsonl'},{tmp_path / 'r2' / 'random.jsonl'}")
    assert code == 2 and "pools the results of different agents" in err


def test_failures_tabulates_why_episodes_failed_and_writes_the_wrong_stops(tmp_path, capsys, dataset_file):
    out = tmp_path / "runs"
    code, _, err = run(capsys, "eval", "--agent", "random", "--dataset", dataset_file, "--out", out, "--quiet", *SMALL)
    assert code == 0, err
    records = [json.loads(line) for line in (out / "random.jsonl").read_text().splitlines()[1:]]
    wrong = [r for r in records if (r["failure"] or {}).get("kind") == "wrong_stop"]
    assert wrong
    code, text, err = run(capsys, "failures", out / "random.jsonl", "--frames", tmp_path / "frames", "--json")
    assert code == 0, err
    obj = json.loads(text)
    assert sum(w["episodes"] for w in obj["wrong_stops"]) == len(wrong)
    assert sorted(obj["frames"]) == sorted(f"wrong_stop_{r['episode_id']}.png" for r in wrong)
    assert all((tmp_path / "frames" / name).is_file() for name in obj["frames"])
    code, text, err = run(capsys, "failures", out / "random.jsonl")
    assert code == 0 and "wrong STOP" in text and "the agent's own STOP" in text


def test_the_stop_rule_records_what_it_stopped_on(open_room):
    from beyond.agents.factory import build_agent
    from beyond.sim.config import EnvConfig, SensorConfig
    from beyond.sim.env import ObjectNavEnv

    cfg = EnvConfig(sensor=SensorConfig(width=64, height=48, semantic_category=True))
    env = ObjectNavEnv(cfg, dataset=open_room(start_xz=(4.0, 4.0)), scene_dir=open_room.scene_dir)
    agent = build_agent("frontier", env=cfg)
    agent.reset()
    obs, _ = env.reset()
    for _ in range(300):
        action = agent.act(obs)["action"]
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert action == 0 and info["success"] == 1.0
    ev = agent.stop_evidence
    target = int(obs["objectgoal"][0])
    assert ev["pixels"] >= 3 and ev["pixels"] == int(ev["mask"].sum()) <= ev["frame_pixels"]
    assert (obs["semantic_category"][..., 0][ev["mask"]] == target).all()  # ground truth: the target itself


def test_compare_twins_pairs_a_dataset_with_its_mesh_twin(tmp_path, capsys, dataset_file):
    from beyond.sim.dataset import ObjectNavDataset
    from beyond.sim.mesh_export import mesh_twin

    scenes = tmp_path / "scenes"
    twin = mesh_twin(ObjectNavDataset.load(dataset_file), scenes).save(scenes / "val.json.gz")
    for name, data, extra in (("box", dataset_file, ()), ("mesh", twin, ("--set", f"env.scenes_dir={scenes}"))):
        code, _, err = run(capsys, "eval", "--agent", "oracle", "--dataset", data, "--out", tmp_path / name, "--quiet",
                           *SMALL, *extra)
        assert code == 0, err
    code, _, err = run(capsys, "compare", tmp_path / "box" / "oracle.jsonl", tmp_path / "mesh" / "oracle.jsonl")
    assert code == 2 and "share no episode" in err
    code, text, err = run(capsys, "compare", "--twins", tmp_path / "box" / "oracle.jsonl",
                          tmp_path / "mesh" / "oracle.jsonl", "--json")
    assert code == 0, err
    c = json.loads(text)
    assert c["episodes"] == 3
    diff = next(iter(c["differences"].values()))
    assert diff["success"]["mean"] == 0.0 and abs(diff["spl"]["mean"]) < 1e-3  # the same walks on the same homes
