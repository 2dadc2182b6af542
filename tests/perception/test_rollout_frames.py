"""Hard frames from rollouts: which frames count as a false stop, a missed stop or a false target,
and the collector's data set (seg_data's format, resumable, config-checked)."""

from types import SimpleNamespace

import numpy as np
import pytest

from beyond.agents.stop_rule import StopRule, StopRuleConfig
from beyond.perception.rollout_frames import RolloutFramesConfig, collect_rollout_frames, frame_kind
from beyond.perception.seg_data import load_seg_data, read_meta
from beyond.sim.config import EnvConfig, SensorConfig

SENSOR = SensorConfig(width=64, height=48)
TARGET, OTHER = 3, 7


def _case(stop_near: bool, truth: int, map_far: bool = False):
    """A frame whose lower half is 0.6 m away (within reach) and upper half 4 m away: the stop
    labels say target on the near half if ``stop_near``, the map labels on the far half if
    ``map_far``; the truth is ``truth`` on the near half and OTHER on the far half."""
    h, w = SENSOR.height, SENSOR.width
    depth = np.full((h, w), (4.0 - SENSOR.min_depth) / (SENSOR.max_depth - SENSOR.min_depth), np.float32)
    depth[h // 2:] = (0.6 - SENSOR.min_depth) / (SENSOR.max_depth - SENSOR.min_depth)
    stop_labels = np.full((h, w), -1, np.int16)
    map_labels = np.full((h, w), -1, np.int16)
    if stop_near:
        stop_labels[h // 2:] = TARGET
    if map_far:
        map_labels[:h // 2] = TARGET
    truth_labels = np.full((h, w), OTHER, np.int16)
    truth_labels[h // 2:] = truth
    agent = SimpleNamespace(stop_rule=StopRule(StopRuleConfig(min_pixels=30, min_height=0.0), SENSOR),
                            last_labels=map_labels)
    step = SimpleNamespace(depth=depth, stop_labels=stop_labels, target=TARGET)
    return agent, step, truth_labels


def test_frame_kinds():
    truth_rule = StopRule(StopRuleConfig(min_height=0.0), SENSOR)
    kind = lambda *case: frame_kind(*_case(*case)[:2], _case(*case)[2], truth_rule, 0.0)  # noqa: E731
    assert kind(True, OTHER) == "false_stop"  # the net's target within reach is something else
    assert kind(True, TARGET) is None  # a right stop
    assert kind(False, TARGET) == "missed_stop"  # the target within reach, the net silent
    assert kind(False, OTHER, True) == "false_target"  # a far target in the map's labels that is not
    assert kind(False, OTHER) is None


def test_config_validation():
    for bad in ({"scale": 0}, {"max_per_episode": 0}, {"min_gap": 1.5}, {"episodes_per_shard": True}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            RolloutFramesConfig(**bad)


@pytest.mark.slow
def test_collection_writes_a_seg_data_set_and_resumes(tmp_path, val_dataset, one_torch_thread):
    path = tmp_path / "episodes.json.gz"
    val_dataset.save(path)
    env = EnvConfig(sensor=SensorConfig(width=128, height=96))
    cfg = RolloutFramesConfig(scale=2, max_per_episode=50, min_gap=1, episodes_per_shard=1)
    counts = collect_rollout_frames(path, tmp_path / "hard", cfg, episodes=2, progress=False, env_config=env)
    meta = read_meta(tmp_path / "hard")
    assert sorted(meta["shards"]) == ["shard_00000.npz", "shard_00001.npz"]
    data = load_seg_data(tmp_path / "hard")
    assert len(data["labels"]) == sum(counts.values()) == sum(s["frames"] for s in meta["shards"].values())
    assert data["rgb"].shape[1:] == (48, 64, 3) and data["labels"].dtype == np.int8
    again = collect_rollout_frames(path, tmp_path / "hard", cfg, episodes=2, progress=False, env_config=env)
    assert again == counts  # complete shards are kept
    with pytest.raises(ValueError, match="another config"):
        collect_rollout_frames(path, tmp_path / "hard", RolloutFramesConfig(scale=2, min_gap=2), episodes=2,
                               progress=False, env_config=env)
