"""Hard frames for the segmentation network, from the agent's own rollouts.

Frames rendered from drawn poses (``seg_data``) show what a camera sees; the frames on which an
agent with learned labels goes wrong are a narrower set: close views of something next to a goal
object, seen at the end of an approach. This module runs an agent (``frontier+learned`` by
default) on an episode dataset of *train* scenes and keeps, with their ground-truth labels:

- ``false_stop`` frames: the frame's own stop labels fire the stop rule (before the mirror's
  second opinion and the map's votes, which catch some of these later), while fewer than half of
  the pixels that fired are the target in truth: the network's confident mistakes within reach;
- ``missed_stop`` frames: the ground-truth stop rule fires and the frame's stop labels do not;
- ``false_target`` frames: a target in the map's labels as large as a stop needs, at any
  distance, that is mostly something else in truth (what fills the map with a false target and
  draws the agent to it).

At most ``max_per_episode`` frames of each kind per episode, at least ``min_gap`` steps apart
(consecutive frames of one approach are nearly the same picture). The output is a segmentation
data set (``seg_data``'s format, ``beyond-segdata-v1``), one shard per ``episodes_per_shard``
episodes, that ``beyond train-seg`` mixes into its batches (``TrainSegConfig.hard_data``). The
agent sees only its usual observations; the ground truth is read by the collector alone.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from beyond.perception.seg_data import FORMAT, downsample_frame, run_shards, shard_name, write_meta
from beyond.sim.dataset import scene_seed

KINDS = ("false_stop", "missed_stop", "false_target")


@dataclass(frozen=True)
class RolloutFramesConfig:
    agent: str = "frontier+learned"
    scale: int = 4  # stored area-averaged by this factor (the network's input resolution)
    max_per_episode: int = 4  # frames of each kind kept per episode
    min_gap: int = 5  # steps between two kept frames of one kind
    episodes_per_shard: int = 20
    seed: int = 0

    def __post_init__(self):
        for name in ("scale", "max_per_episode", "min_gap", "episodes_per_shard"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def frame_kind(agent, step, truth_labels: np.ndarray, truth_rule, pitch: float) -> str | None:
    """``false_stop``, ``missed_stop``, ``false_target`` or None for one perceived step (see the
    module docstring): ``truth_labels`` are the ground-truth task ids of the frame, ``truth_rule``
    the ground-truth agent's stop rule."""
    fired = agent.stop_rule.evidence(step.depth, step.stop_labels, step.target, pitch)
    if fired is not None:
        right = np.count_nonzero(truth_labels[fired] == step.target)
        return "false_stop" if 2 * right < np.count_nonzero(fired) else None
    if truth_rule.should_stop(step.depth, truth_labels, step.target, pitch):
        return "missed_stop"
    said = np.asarray(agent.last_labels) == step.target  # the map's labels
    if np.count_nonzero(said) >= agent.stop_rule.config.min_pixels * said.size / (640 * 480):
        return "false_target" if 2 * np.count_nonzero(truth_labels[said] == step.target) < np.count_nonzero(said) \
            else None
    return None


def episode_frames(env, agent, k: int, config: RolloutFramesConfig, truth_rule) -> list[dict]:
    """Runs episode ``k`` to its end and returns the kept frames: {"kind", "rgb", "depth",
    "labels", "pose"} at the stored scale."""
    agent.reset()
    obs, _ = env.reset(options={"episode_index": int(k)})
    scene = float(scene_seed(env.dataset.episodes[int(k)].scene_id))
    hidden = {"semantic_category", "semantic"}
    kept: list[dict] = []
    last = {kind: -10**9 for kind in KINDS}
    count = {kind: 0 for kind in KINDS}
    done, t = False, 0
    while not done:
        truth = np.asarray(obs["semantic_category"])[..., 0]
        state = env.task.agent_state
        pitch = float(state.pitch)
        step = agent.perceive({key: v for key, v in obs.items() if key not in hidden})
        kind = frame_kind(agent, step, truth, truth_rule, pitch)
        if kind is not None and count[kind] < config.max_per_episode and t - last[kind] >= config.min_gap:
            depth = np.asarray(step.depth, dtype=np.float32)
            depth = depth[..., 0] if depth.ndim == 3 else depth
            rgb, d, lab = downsample_frame(np.asarray(obs["rgb"]), depth, truth.astype(np.int8), config.scale)
            x, _, z = (float(v) for v in state.position)
            kept.append({"kind": kind, "rgb": rgb, "depth": d.astype(np.float16), "labels": lab,
                         "pose": (scene, x, z, float(state.yaw), pitch)})
            count[kind] += 1
            last[kind] = t
        obs, _, term, trunc, _ = env.step(int(agent.act_perceived(step)["action"]))
        done, t = term or trunc, t + 1
    return kept


def _collect_shard(job) -> tuple[int, dict]:
    """Runs one shard's episodes and writes the shard (atomically); returns (shard index, its meta
    entry). Runs in the worker processes, so that frames never travel between them."""
    from beyond.agents.factory import build_agent
    from beyond.agents.stop_rule import StopRule, StopRuleConfig
    from beyond.eval.runner import episode_seed, with_sensors
    from beyond.sim.dataset import ObjectNavDataset
    from beyond.sim.env import ObjectNavEnv

    out, gi, first, last, dataset, config, agent_config, env_config = job
    data = ObjectNavDataset.load(dataset)
    probe = build_agent(config.agent, 0, env_config, agent_config)
    env = ObjectNavEnv(with_sensors(with_sensors(env_config, probe.required_sensors), {"semantic_category"}),
                       dataset=data)
    truth_rule = StopRule(StopRuleConfig(), env.config.sensor)
    frames = []
    for k in range(first, last):
        agent = build_agent(config.agent, episode_seed(config.seed, k), env_config, agent_config)
        frames += episode_frames(env, agent, k, config, truth_rule)
    h, w = env.config.sensor.height // config.scale, env.config.sensor.width // config.scale
    empty = {"rgb": ((0, h, w, 3), np.uint8), "depth": ((0, h, w), np.float16), "labels": ((0, h, w), np.int8)}
    arrays = {k: np.stack([f[k] for f in frames]) if frames else np.zeros(*empty[k]) for k in empty}
    arrays["poses"] = np.array([f["pose"] for f in frames], np.float32).reshape(-1, 5)
    arrays["kinds"] = np.array([KINDS.index(f["kind"]) for f in frames], np.int8)
    name = shard_name(gi)
    tmp = Path(out) / (name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    os.replace(tmp, Path(out) / name)
    return gi, {"frames": len(frames), "episodes": [first, last],
                **{kind: sum(f["kind"] == kind for f in frames) for kind in KINDS}}


def collect_rollout_frames(dataset: str | Path, out: str | Path, config: RolloutFramesConfig = RolloutFramesConfig(),
                           episodes: int | None = None, progress: bool = True, agent_config=None,
                           env_config=None, workers: int = 1) -> dict:
    """Writes (or completes: complete shards are kept) the hard-frame data set ``out`` from the
    episodes of ``dataset`` (the first ``episodes``, or all), driven by ``config.agent`` built
    with ``agent_config`` (``beyond.agents.factory.AgentConfig``; None: the defaults) for
    ``env_config``, in ``workers`` processes (the frames do not depend on it); returns the frame
    counts by kind."""
    from dataclasses import asdict

    from beyond.agents.factory import resolve_agent
    from beyond.sim.config import EnvConfig
    from beyond.sim.dataset import ObjectNavDataset

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    total = len(ObjectNavDataset.load(dataset).episodes)
    n = total if episodes is None else min(int(episodes), total)
    env_config = env_config or EnvConfig()
    sensor = env_config.sensor
    if sensor.width % config.scale or sensor.height % config.scale:
        raise ValueError(f"scale {config.scale} must divide the resolution {sensor.width}x{sensor.height}")
    resolved = resolve_agent(config.agent, agent_config)  # unknown agents and bad weights: before any work
    cfg = json.loads(json.dumps({"source": "rollouts", "dataset": str(dataset), "episodes": n, **asdict(config),
                                 "agent_config": asdict(resolved.config), "sensor": asdict(sensor),
                                 "task": asdict(env_config.task)}))
    meta_path = out / "meta.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("config") != cfg:
            raise ValueError(f"{out} holds hard frames collected with another config; choose another directory")
    else:
        meta = {"format": FORMAT, "config": cfg, "shards": {}}
    per = config.episodes_per_shard
    bar = tqdm(total=n, desc=f"hard frames ({config.agent})", unit="ep", disable=not progress)
    jobs = []
    for gi, first in enumerate(range(0, n, per)):
        if shard_name(gi) in meta["shards"] and (out / shard_name(gi)).exists():
            bar.update(min(per, n - first))
        else:
            jobs.append((str(out), gi, first, min(first + per, n), str(dataset), config, agent_config, env_config))
    for gi, entry in run_shards(_collect_shard, jobs, workers):
        meta["shards"][shard_name(gi)] = entry
        write_meta(meta, out)
        bar.update(entry["episodes"][1] - entry["episodes"][0])
    bar.close()
    return {kind: sum(s[kind] for s in meta["shards"].values()) for kind in KINDS}
