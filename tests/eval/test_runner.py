import json
from dataclasses import replace

import imageio.v3 as iio
import numpy as np
import pytest

import beyond.eval.runner as runner_mod
from beyond.agents.base import GroundTruthAgent
from beyond.agents.factory import AGENT_NAMES, build_agent
from beyond.agents.oracle_agent import OracleAgent
from beyond.agents.random_agent import RandomAgent
from beyond.eval.results import summarize
from beyond.eval.runner import (EpisodeRunner, dataset_identity, episode_seed, evaluate, parse_shard, read_results,
                                shard_indices, with_sensors)
from beyond.eval.video import AGENT, PANEL, EpisodeFrames, agent_map_image, frame_size, letterbox
from beyond.sim.categories import NUM_CATEGORIES
from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig, TaskConfig
from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.episodes import generate_dataset
from beyond.sim.topdown import category_colours

SMALL = EnvConfig(sensor=SensorConfig(width=64, height=48))


@pytest.fixture(scope="module")
def dataset():
    """1 val scene x 3 episodes (generated once per module)."""
    return generate_dataset(EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=3), progress=False)


def strip(records):
    """Records without the wall-clock time (the only field allowed to differ between runs)."""
    return [{k: v for k, v in r.items() if k != "time_s"} for r in records]


def run(agent, dataset, path, **kw):
    kw.setdefault("progress", False)
    return evaluate(agent, dataset, SMALL, path, **kw)


# ---- factory ------------------------------------------------------------------------------------
def test_factory_builds_named_agents():
    assert AGENT_NAMES == ("random", "oracle", "frontier", "frontier-oracle", "ddppo", "beyond", "beyond-polar")
    a = build_agent("random", seed=7)
    assert isinstance(a, RandomAgent) and a.seed == 7
    assert isinstance(build_agent("oracle"), OracleAgent)
    with pytest.raises(ValueError, match="random, oracle, frontier, frontier-oracle, ddppo, beyond, beyond-polar"):
        build_agent("walker")
    from beyond.agents.ddppo_agent import DDPPOAgent

    agent = build_agent("ddppo")  # the shipped baseline, loaded strictly
    assert isinstance(agent, DDPPOAgent) and agent.model.config.hidden_size == 256


# ---- the loop ---------------------------------------------------------------------------------
def test_oracle_succeeds_through_the_runner(dataset, tmp_path):
    res = run("oracle", dataset, tmp_path / "oracle.jsonl")
    assert [r["episode_index"] for r in res.records] == [0, 1, 2]
    assert all(r["success"] == 1.0 for r in res.records)
    assert all(0.5 < r["spl"] <= 1.0 and r["distance_to_goal"] < 0.1 for r in res.records)
    r = res.records[0]
    assert set(r) >= {"episode_id", "episode_index", "scene_id", "object_category", "success", "spl", "softspl",
                      "distance_to_goal", "num_steps", "num_collisions", "time_s", "actions"}
    assert len(r["actions"]) == r["num_steps"] and r["actions"][-1] == 0  # ends with STOP
    assert r["scene_id"] == dataset.episodes[0].scene_id and r["object_category"] == dataset.episodes[0].object_category
    header, recs = read_results(tmp_path / "oracle.jsonl")
    assert header["kind"] == "header" and header["agent"] == "oracle" and header["shard"] is None
    assert header["config"] == {"resolution": [64, 48], "hfov": 79.0, "max_steps": 500, "success_distance": 0.1}
    assert header["dataset"]["num_episodes"] == 3 and len(header["dataset"]["hash"]) == 16
    assert strip(recs) == strip(res.records)


class SpyAgent(GroundTruthAgent):
    """Records what the runner does to it."""

    log: list = []

    def __init__(self, seed, sensors=frozenset()):
        self.seed = seed
        self.required_sensors = frozenset(sensors)
        self.task = None

    def reset(self):
        self.log.append(("reset", self.seed, self.task))

    def bind_ground_truth(self, task):
        super().bind_ground_truth(task)
        self.log.append(("bind", task.episode.episode_id, task.num_steps))

    def act(self, observations):
        self.log.append(("act", sorted(observations)))
        return {"action": "STOP"}


def test_habitat_loop_order_and_sensor_visibility(dataset, tmp_path, monkeypatch):
    SpyAgent.log = []
    spy = lambda name, seed=0, env=None, config=None: SpyAgent(seed, {"semantic_category"})  # noqa: E731
    monkeypatch.setattr(runner_mod, "build_agent", spy)
    res = run("random", dataset, tmp_path / "spy.jsonl", indices=[1, 2], video_dir=tmp_path / "v")
    log = SpyAgent.log  # the validation and probe builds are never reset
    # per episode: a fresh agent (seeded from the episode), reset before env.reset, bind after it, then act
    assert log == [("reset", episode_seed(0, 1), None), ("bind", "1", 0),
                   ("act", ["compass", "depth", "gps", "objectgoal", "rgb", "semantic_category"]),
                   ("reset", episode_seed(0, 2), None), ("bind", "2", 0),
                   ("act", ["compass", "depth", "gps", "objectgoal", "rgb", "semantic_category"])]
    # the video needs the `semantic` sensor, which the agent never sees; results record STOP
    assert (tmp_path / "v" / "random" / "1.mp4").is_file()
    assert [r["actions"] for r in res.records] == [[0], [0]]


def test_with_sensors_validates_names():
    assert with_sensors(SMALL, {"semantic", "rgb"}).sensor.semantic is True
    with pytest.raises(ValueError, match="lidar"):
        with_sensors(SMALL, {"lidar"})


# ---- determinism ------------------------------------------------------------------------------
def test_random_agent_deterministic_across_runs_and_workers(dataset, tmp_path):
    a = run("random", dataset, tmp_path / "a.jsonl", seed=5)
    b = run("random", dataset, tmp_path / "b.jsonl", seed=5)
    c = run("random", dataset, tmp_path / "c.jsonl", seed=5, workers=2)
    assert strip(a.records) == strip(b.records) == strip(c.records)
    assert sorted(c.evaluated) == [0, 1, 2]
    # the seed matters: another base seed gives other actions somewhere
    seeds = [run("random", dataset, tmp_path / f"s{s}.jsonl", seed=s).records for s in (6, 7)]
    assert any(x["actions"] != y["actions"] for recs in seeds for x, y in zip(recs, a.records))
    # the per-episode seed is a pure function of (seed, index)
    assert [r["agent_seed"] for r in a.records] == [episode_seed(5, k) for k in range(3)]
    assert len({episode_seed(5, k) for k in range(100)}) == 100


# ---- resuming ---------------------------------------------------------------------------------
def test_resume_evaluates_only_missing_episodes(dataset, tmp_path):
    full = run("random", dataset, tmp_path / "full.jsonl", seed=1)
    path = tmp_path / "part.jsonl"
    first = run("random", dataset, path, seed=1, max_episodes=2)
    assert first.evaluated == [0, 1] and len(first.records) == 2
    second = run("random", dataset, path, seed=1)
    assert second.evaluated == [2] and second.skipped == 2
    assert strip(second.records) == strip(full.records)
    assert summarize(second.records) == summarize(full.records)
    third = run("random", dataset, path, seed=1)
    assert third.evaluated == [] and third.skipped == 3
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[0])["kind"] == "header"


def test_torn_last_line_is_dropped_and_redone(dataset, tmp_path):
    path = tmp_path / "r.jsonl"
    full = run("oracle", dataset, path)
    text = path.read_text()
    last = text.splitlines()[-1]
    path.write_text(text[: len(text) - len(last) // 2 - 1])  # a crash half-way through the last record
    _, recs = read_results(path)
    assert len(recs) == 2
    again = run("oracle", dataset, path)
    assert again.evaluated == [2]
    assert strip(again.records) == strip(full.records)
    assert all(json.loads(line) for line in path.read_text().splitlines())
    # a complete but garbled last line is tolerated too
    path.write_text(path.read_text() + "{not json\n")
    assert run("oracle", dataset, path).evaluated == []
    assert len(path.read_text().splitlines()) == 4


def test_corrupt_line_in_the_middle_is_an_error(dataset, tmp_path):
    path = tmp_path / "r.jsonl"
    run("random", dataset, path)
    lines = path.read_text().splitlines()
    lines[1] = lines[1][:10]
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="line 2"):
        run("random", dataset, path)


def test_resume_mismatch_is_an_error_naming_it(dataset, tmp_path):
    path = tmp_path / "r.jsonl"
    run("random", dataset, path, max_episodes=1)
    with pytest.raises(ValueError, match="agent.*'random' in the file, 'oracle' now"):
        run("oracle", dataset, path)
    moved = ObjectNavDataset([replace(e, scene_id="test/apt_2000000") for e in dataset.episodes],
                             dataset.goals_by_category)
    with pytest.raises(ValueError, match="mismatched dataset: index 0 is '.*' of val/.* in the file, '.*' of test/apt_2000000"):
        run("random", moved, path)  # refused before any episode of it is loaded
    with pytest.raises(ValueError, match="dataset.split: None in the file, 'test' now"):
        run("random", dataset, path, identity=dataset_identity(dataset, [0, 1, 2], split="test"))
    with pytest.raises(ValueError, match="config.*max_steps"):
        evaluate("random", dataset, replace(SMALL, task=TaskConfig(max_steps=100)), path, progress=False)
    with pytest.raises(ValueError, match="env.*forward_step"):
        evaluate("random", dataset, replace(SMALL, task=TaskConfig(forward_step=0.2)), path, progress=False)
    with pytest.raises(ValueError, match="shard"):
        run("random", dataset, path, shard=(0, 2))
    with pytest.raises(ValueError, match="seed"):
        run("random", dataset, path, seed=3)
    assert len(read_results(path)[1]) == 1  # nothing was written by the refused runs


def test_resume_with_fewer_or_more_of_the_same_episodes(dataset, tmp_path):
    path = tmp_path / "r.jsonl"
    first = run("random", dataset, path, indices=[0, 1])
    fewer = run("random", dataset, path, indices=[0])
    assert fewer.evaluated == [] and fewer.skipped == 1 and fewer.records == first.records[:1]
    more = run("random", dataset, path, indices=[0, 1, 2])
    assert more.evaluated == [2] and more.skipped == 2 and [r["episode_index"] for r in more.records] == [0, 1, 2]


def test_a_file_being_written_is_refused(dataset, tmp_path):
    fcntl = pytest.importorskip("fcntl")
    path = tmp_path / "r.jsonl"
    run("random", dataset, path, max_episodes=1)
    with open(path, "a") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(ValueError, match="another evaluation"):
            run("random", dataset, path)
    assert run("random", dataset, path).evaluated == [1, 2]


# ---- shards -----------------------------------------------------------------------------------
def test_shards_partition_the_episodes(dataset, tmp_path):
    full = run("random", dataset, tmp_path / "full.jsonl")
    parts = [run("random", dataset, tmp_path / f"s{i}.jsonl", shard=(i, 2)) for i in range(2)]
    assert [r["episode_index"] for r in parts[0].records] == [0, 2]
    assert [r["episode_index"] for r in parts[1].records] == [1]
    merged = sorted(parts[0].records + parts[1].records, key=lambda r: r["episode_index"])
    assert strip(merged) == strip(full.records)
    assert read_results(tmp_path / "s1.jsonl")[0]["shard"] == [1, 2]
    assert shard_indices(range(10), (2, 3)) == [2, 5, 8]
    ks = [k for i in range(4) for k in shard_indices(range(11), (i, 4))]
    assert sorted(ks) == list(range(11))


@pytest.mark.parametrize("text", ["2/2", "-1/3", "1/0", "a/b", "3"])
def test_bad_shards(text):
    with pytest.raises(ValueError, match="shard"):
        parse_shard(text)


def test_bad_inputs(dataset, tmp_path):
    with pytest.raises(ValueError, match="unknown agent"):
        run("nobody", dataset, tmp_path / "x.jsonl")
    with pytest.raises(ValueError, match="outside"):
        run("random", dataset, tmp_path / "x.jsonl", indices=[7])
    assert not (tmp_path / "x.jsonl").exists()


# ---- videos -----------------------------------------------------------------------------------
def test_video_has_one_frame_per_step_plus_one(dataset, tmp_path):
    res = run("oracle", dataset, tmp_path / "o.jsonl", indices=[0, 2], video_dir=tmp_path / "video")
    for r in res.records:
        frames = list(iio.imiter(tmp_path / "video" / "oracle" / f"{r['episode_id']}.mp4"))
        assert len(frames) == r["num_steps"] + 1 + 8  # and the end card, held 1 s at 8 frames/s
        assert frames[0].shape[:2] == frame_size() and frames[0].shape[1] % 2 == 0
        assert not list((tmp_path / "video" / "oracle").glob("*.part.mp4"))  # only whole videos remain


def test_agent_map_panel():
    s = 60
    m = np.zeros((NUM_CATEGORIES + 4, s, s), dtype=np.float32)
    m[0, 10, 10:20] = 1  # obstacle
    m[1 + 5, 30, 30] = 1  # a sofa (task id 5)
    m[1 + 2, 40, 5] = 1  # a picture (task id 2), the target
    m[23, 50, 20:30] = 1  # trajectory
    state = {"map": m, "agent_cell": (50, 29), "global_goal": (5, 55), "local_goal": (20, 40),
             "path": np.array([[45, 35], [44, 36]])}
    img = agent_map_image(state, target=2, crop=False)
    assert img.shape == (s, s, 3)
    assert tuple(img[10, 15]) == (95, 95, 95)
    assert tuple(img[30, 30]) == tuple(category_colours()[5])
    assert tuple(img[40, 5]) == (255, 0, 255)  # the target, highlighted
    assert tuple(img[50, 22]) == (40, 90, 230)
    assert tuple(img[50, 29]) == AGENT
    assert tuple(img[5, 55]) == (20, 170, 40) and tuple(img[20, 40]) == (250, 150, 0)
    assert tuple(img[45, 35]) == (0, 190, 200)
    # a big, mostly empty map is cropped to a square around what is on it
    big = np.zeros((NUM_CATEGORIES + 4, 500, 500), dtype=np.float32)
    big[0, 200, 200:230] = 1
    crop = agent_map_image({"map": big, "agent_cell": (210, 215)}, min_crop=80, margin=20)
    assert crop.shape == (80, 80, 3)
    assert (np.all(crop == (95, 95, 95), axis=2)).sum() == 30 and (np.all(crop == AGENT, axis=2)).any()
    assert agent_map_image({"map": big}, crop=True).shape == (80, 80, 3)
    explored = np.zeros((500, 500), bool)
    explored[100:300, 150:250] = True
    img = agent_map_image({"map": big, "explored": explored}, margin=0)
    assert img.shape == (200, 200, 3) and tuple(img[0, 0]) == (205, 205, 205)
    # robust to missing and malformed keys
    assert agent_map_image({}) is None and agent_map_image({"map": np.zeros((3, 4, 4))}) is None
    img = agent_map_image({"map": m, "agent_cell": "here", "global_goal": None, "path": [[1e9, -5]]}, target=None)
    assert img.shape == (s, s, 3)
    assert letterbox(np.zeros((30, 60, 3), np.uint8)).shape == (PANEL, PANEL, 3)


def test_frames_keep_one_size_whatever_the_map_source(dataset):
    env = EpisodeRunner("oracle", with_sensors(SMALL, {"semantic"}), dataset).env
    obs, _ = env.reset(options={"episode_index": 0})
    frames = EpisodeFrames(env)
    m = np.zeros((NUM_CATEGORIES + 4, 100, 100), dtype=np.float32)
    a = frames.frame(obs, {})
    b = frames.frame(obs, {"map": m, "agent_cell": (50, 50)})
    assert a.shape == b.shape == frames.shape
    assert not np.array_equal(a, b)


def test_identity_hash_depends_on_episodes(dataset):
    a = dataset_identity(dataset, [0, 1, 2])
    assert a == dataset_identity(dataset, [0, 1, 2])
    assert a["hash"] != dataset_identity(dataset, [0, 1])["hash"]
    assert a["hash"] != dataset_identity(dataset, [0, 2, 1])["hash"]


# ---- the agent's config and weights ---------------------------------------------------------------
TINY = replace(SMALL, task=replace(SMALL.task, max_steps=16))  # past the 12-step look around: decisions


def test_header_records_the_agent_config_and_its_weights(dataset, tmp_path):
    import shutil

    from beyond.agents.factory import AgentConfig, GlobalPolicyWeightsConfig, file_sha256
    from beyond.policies.global_policy_weights import SHIPPED_POLICY

    mine = tmp_path / "mine.pt"
    shutil.copy(SHIPPED_POLICY["polar"], mine)
    config = AgentConfig(global_policy=GlobalPolicyWeightsConfig(str(mine)), decision_interval=2)
    path = tmp_path / "a.jsonl"
    res = evaluate("beyond-polar+greedy", dataset, TINY, path, indices=[0], agent_config=config, progress=False)
    header = res.header
    assert header["agent"].startswith("beyond-polar+greedy+k2@policy-")
    assert header["agent_config"]["config"]["decision_interval"] == 2
    assert header["agent_config"]["weights"]["policy"]["sha256"] == file_sha256(mine)
    assert header["agent_config"]["weights"]["policy"]["path"] == str(mine.resolve())
    assert runner_mod.agent_config_from_header(header) == ("beyond-polar", runner_mod.resolve_agent(
        "beyond-polar+greedy", config).config)
    # the same weights moved elsewhere resume the file; other weights under the same name do not
    moved = tmp_path / "moved.pt"
    shutil.move(mine, moved)
    again = evaluate("beyond-polar+greedy", dataset, TINY, path, indices=[0, 1], progress=False,
                     agent_config=replace(config, global_policy=GlobalPolicyWeightsConfig(str(moved))))
    assert again.skipped == 1 and again.evaluated == [1]
    other = tmp_path / "other.pt"
    torch_obj = __import__("torch").load(moved, weights_only=True)
    __import__("torch").save({**torch_obj, "card": {"changed": True}}, other)
    with pytest.raises(ValueError, match="agent_config"):
        evaluate("beyond-polar+greedy", dataset, TINY, path, indices=[0], progress=False,
                 agent_config=replace(config, global_policy=GlobalPolicyWeightsConfig(str(other))))


def test_video_episodes_films_only_the_first_ones(dataset, tmp_path):
    res = run("random", dataset, tmp_path / "r.jsonl", video_dir=tmp_path / "v", video_episodes=1)
    assert len(res.records) == 3
    assert sorted(p.name for p in (tmp_path / "v" / "random").glob("*.mp4")) == [f"{res.records[0]['episode_id']}.mp4"]
    # a resume asking for more videos replays the missing ones, checked against their records
    again = run("random", dataset, tmp_path / "r.jsonl", video_dir=tmp_path / "v", video_episodes=2)
    assert again.evaluated == [] and again.replayed == [1]
    assert len(list((tmp_path / "v" / "random").glob("*.mp4"))) == 2


def test_a_sampling_beyond_agent_is_deterministic_given_its_seed(dataset, tmp_path):
    a = run("beyond+greedy+sample", dataset, tmp_path / "a.jsonl", indices=[0, 1])
    b = run("beyond+greedy+sample", dataset, tmp_path / "b.jsonl", indices=[0, 1], workers=2)
    assert strip(a.records) == strip(b.records)


# ---- why episodes fail ------------------------------------------------------------------------------
def test_failure_of_names_what_ended_an_episode():
    from types import SimpleNamespace

    from beyond.eval.runner import failure_of

    mask = np.zeros((4, 4), dtype=bool)
    mask[1:3, 1:3] = True  # 4 pixels fired the stop rule
    truth = np.full((4, 4, 1), -1, dtype=np.int16)
    truth[1, 1:3] = 7  # chest_of_drawers under 2 of them, nothing under the others
    truth[2, 1] = 8  # plant under one
    agent = SimpleNamespace(stop_evidence={"mask": mask, "pixels": 4, "frame_pixels": 6})
    info = {"object_category": "plant", "distance_to_goal": 8.0}
    f = failure_of([1, 2, 0], {"semantic_category": truth}, [], info, agent)
    assert f == {"kind": "wrong_stop", "target": "plant", "distance_to_goal": 8.0, "pixels": 4, "frame_pixels": 6,
                 "confidence": None, "true": {"chest_of_drawers": 2, "none": 1, "plant": 1}}
    # a time-out: stuck when the agent ends under 1 m from where it was 100 steps before
    still = [(np.array([1.0, 0.0, 1.0]), c) for c in range(150)]
    f = failure_of([1] * 149, {}, still, {"object_category": "bed"}, SimpleNamespace())
    assert f["kind"] == "timeout" and f["mode"] == "stuck" and f["collisions"] == 100 and f["moved"] == 0.0
    walking = [(np.array([0.1 * t, 0.0, 0.0]), 0) for t in range(150)]
    assert failure_of([1] * 149, {}, walking, {"object_category": "bed"}, SimpleNamespace())["mode"] == "exploring"
    # with the runner's counts of the frames with the target in view, and of those the agent labelled it in
    f = failure_of([1] * 149, {}, walking, {"object_category": "bed"}, SimpleNamespace(), (22, 0))
    assert f["target_in_view"] == 22 and f["target_labelled"] == 0
    assert failure_of([1] * 149, {}, walking, {"object_category": "bed"}, SimpleNamespace(), (3, None))[
        "target_labelled"] is None


def test_target_sight_is_the_target_in_view_and_whether_the_agent_named_it():
    from beyond.eval.runner import target_sight

    truth = np.full((20, 20, 1), -1, dtype=np.int16)
    truth[:2, :1] = 6  # 2 pixels of 400 = 0.5 %: just in view
    labels = np.full((20, 20), -1, dtype=np.int16)
    assert target_sight(truth, labels, 6) == (True, False)
    labels[0, 0] = 6  # one of its 2 pixels named: >= 30 %
    assert target_sight(truth, labels, 6) == (True, True)
    assert target_sight(truth, None, 6) == (True, None)  # an agent without labels
    truth[1, 0] = -1  # 1 pixel: 0.25 %, not in view
    assert target_sight(truth, labels, 6) == (False, False) and target_sight(truth, labels, 5) == (False, False)


def test_records_say_why_episodes_failed(dataset, tmp_path):
    from beyond.eval.results import summarize_failures

    res = run("random", dataset, tmp_path / "r.jsonl")  # random STOPs away from the goals at once or soon
    short = replace(SMALL, task=replace(SMALL.task, max_steps=3))
    stuck = evaluate("oracle", dataset, short, tmp_path / "o.jsonl", progress=False)
    assert all(r["failure"]["kind"] == "wrong_stop" for r in res.records if not r["success"])
    assert all(r["failure"] == {"kind": "timeout", "mode": "stuck", "moved": pytest.approx(r["failure"]["moved"]),
                                "collisions": r["failure"]["collisions"], "target_in_view": r["failure"]["target_in_view"],
                                "target_labelled": None} for r in stuck.records)  # the oracle has no labels
    s = summarize_failures(stuck.records)
    assert s["timeouts"] == {"stuck": 3} and s["successes"] == 0 and not s["wrong_stops"]
    assert sum(s["timeout_sight"].values()) == 3 and set(s["timeout_sight"]) <= {"never in view", "in view"}
    synthetic = [{"success": 0.0, "failure": {"kind": "timeout", "mode": "exploring", "target_in_view": v,
                                              "target_labelled": n}} for v, n in ((0, 0), (5, 0), (5, 2), (4, 1))]
    assert summarize_failures(synthetic)["timeout_sight"] == {"never in view": 1, "in view, never labelled": 1,
                                                             "labelled": 2}
    s = summarize_failures(res.records + [{"success": 0.0}])
    assert s["unrecorded"] == 1 and sum(s["wrong_stops"].values()) == sum(1 for r in res.records if not r["success"])


def test_records_carry_the_first_chance_to_stop_and_the_stop_decision_is_scored(dataset, tmp_path):
    from beyond.eval.results import summarize_failures

    res = evaluate("frontier", dataset, SMALL, tmp_path / "f.jsonl", progress=False)
    # with ground-truth labels the frontier agent STOPs when the runner's rule fires too: its
    # successes had their chance, on the step of the STOP at the latest
    assert any(r["success"] for r in res.records)
    for r in res.records:
        if r["success"]:
            assert r["first_chance"] is not None and r["first_chance"] <= r["num_steps"] - 1
    s = summarize_failures(res.records)["stop"]
    assert s["stops"] == len(res.records) and s["precision"] == pytest.approx(
        sum(r["success"] for r in res.records) / len(res.records))
    # synthetic: 3 STOPs of which 1 right, 2 episodes with a chance, one of them missed
    records = [{"success": 1.0, "actions": [1, 0], "first_chance": 1, "failure": None},
               {"success": 0.0, "actions": [0], "first_chance": None, "failure": {"kind": "wrong_stop"}},
               {"success": 0.0, "actions": [1, 0], "first_chance": 0, "failure": {"kind": "wrong_stop"}},
               {"success": 0.0, "actions": [1, 1], "first_chance": None, "failure": {"kind": "timeout", "mode": "x"}}]
    records[0]["vetoed_stops"], records[3]["vetoed_stops"] = 2, 5  # a stop check turned STOPs down in two
    records[0]["stop_mode"], records[2]["stop_mode"] = "last_step", "last_step"  # the last-step rule: 1 of 2 right
    records[2]["unconfirmed_stops"] = 1  # a second view turned a STOP down in one episode, which failed
    s = summarize_failures(records)["stop"]
    assert s == {"stops": 3, "precision": pytest.approx(1 / 3), "chances": 2, "recall": 0.5, "missed": 1,
                 "vetoed": 2, "vetoed_successes": 1, "unconfirmed": 1, "unconfirmed_successes": 0,
                 "end_of_episode": {"last_step": [2, 1]}}
    assert all("stop_mode" not in r for r in res.records)  # the last-step rule is off by default
    assert all("vetoed_stops" not in r for r in res.records)  # no stop check: nothing vetoed
    assert all("unconfirmed_stops" not in r for r in res.records)  # ground truth: no second view


def test_stop_mode_names_the_end_of_episode_rule_that_called_stop():
    from types import SimpleNamespace

    from beyond.eval.runner import stop_mode

    assert stop_mode([1, 0], SimpleNamespace(stop_evidence={"pixels": 0, "last_step": True})) == "last_step"
    assert stop_mode([1, 0], SimpleNamespace(stop_evidence={"pixels": 900})) is None  # the ordinary rule
    assert stop_mode([1, 1], SimpleNamespace(stop_evidence={"last_step": True})) is None  # no STOP: no stop mode
    assert stop_mode([0], SimpleNamespace()) is None  # an agent without stop evidence (oracle, ddppo)
