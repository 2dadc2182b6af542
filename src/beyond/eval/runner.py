"""Evaluating agents on episode datasets, the Habitat way (SPEC.md section 4), resumably.

For each episode index k: a fresh agent ``build_agent(name, episode_seed(seed, k), env_config,
agent_config)``,
``agent.reset()``, ``obs, info = env.reset(options={"episode_index": k})``, then for a
``GroundTruthAgent`` ``agent.bind_ground_truth(env.task)``, then
``obs, r, term, trunc, info = env.step(agent.act(obs)["action"])`` until ``term or trunc``.
The agent sees only the standard sensors plus the ones it lists in ``required_sensors`` (the
``semantic_category`` sensor switched on for videos is hidden from agents that do not ask for it),
so videos never change results.
Because every episode gets its own agent, seeded from the episode index, results are the same
whatever the number of workers, the shard or the order in which episodes run or resume.

Results file (JSON lines, one object per line, flushed per line):

- line 1, the header: ``{"kind": "header", "version": 3, "agent" (its label, ``agent_label``),
  "agent_config": {"label", "name", "config" (the effective ``AgentConfig``), "weights": {part:
  {"weights", "path", "sha256"}}}, "seed", "dataset": {"path", "split", "generated",
  "num_episodes", "hash"}, "config": {"resolution", "hfov", "max_steps", "success_distance"},
  "env": {"sensor": {...}, "task": {...}}, "shard": [i, n] | null}``;
- then one record per finished episode, in completion order: ``{"kind": "episode",
  "episode_id", "episode_index", "episode_key", "scene_id", "object_category", "success", "spl", "softspl",
  "distance_to_goal", "num_steps", "num_collisions", "time_s", "agent_seed", "actions": [...],
  "first_chance", "failure"}``: ``first_chance`` is the number of actions after which the target
  was first in view and within reach by the ground-truth stop rule (None: never; measured by the
  runner for the stop decision's recall, never shown to the agent), ``failure`` what ended an
  unsuccessful episode (``failure_of``).

Re-running the same evaluation on an existing file resumes it: the header must match (agent,
its config and the SHA-256 of its weights, not their paths; seed, split, config, shard; otherwise
a ``ValueError`` names what differs) and every record must be
of the dataset's episode at its index (``episode_key``); finished episodes are skipped and a torn
last line (a crash mid-write) is dropped and redone. The episodes asked for may be fewer or more
than before (``--episodes 5`` on a file of 100 resumes those 5); the header's dataset entry
describes the evaluation that started the file.
"""

from __future__ import annotations

import hashlib
import json
from collections import deque
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from beyond.agents.base import GroundTruthAgent
from beyond.agents.stop_rule import StopRule, StopRuleConfig
from beyond.agents.factory import AgentConfig, agent_record, build_agent, resolve_agent
from beyond.sim.config import EnvConfig
from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.actions import STOP, parse_action

FORMAT_VERSION = 3  # 2: records carry their episode_key; 3: the header carries the agent's config and weights
STANDARD_SENSORS = frozenset({"rgb", "depth", "objectgoal", "gps", "compass"})
OPTIONAL_SENSORS = ("semantic", "semantic_category")  # boolean switches of SensorConfig
RECORD_METRICS = ("success", "spl", "softspl", "distance_to_goal")


# ---- identities -------------------------------------------------------------------------------
def episode_seed(seed: int, episode_index: int) -> int:
    """The agent seed of one episode: a stable hash of (base seed, episode index)."""
    return int(np.random.SeedSequence([int(seed), int(episode_index)]).generate_state(1, np.uint32)[0])


def _episode_identity(e) -> bytes:
    return json.dumps([e.episode_id, e.scene_id, e.object_category, list(e.start_position),
                       list(e.start_rotation)]).encode()


def dataset_hash(dataset: ObjectNavDataset, indices) -> str:
    """SHA-256 (first 16 hex digits) over the ids, scenes, categories and starts of the episodes."""
    h = hashlib.sha256()
    for k in indices:
        h.update(_episode_identity(dataset.episodes[k]))
    return h.hexdigest()[:16]


def episode_key(dataset: ObjectNavDataset, k: int) -> str:
    """SHA-256 (first 16 hex digits) of episode ``k``'s id, scene, category and start: what a
    record is checked against when a results file is resumed."""
    return hashlib.sha256(_episode_identity(dataset.episodes[k])).hexdigest()[:16]


def dataset_identity(dataset: ObjectNavDataset, indices, path=None, split=None, generated=None) -> dict:
    """What identifies the evaluated episodes: their source and a hash of their contents."""
    return {"path": str(Path(path).resolve()) if path else None, "split": split, "generated": generated,
            "num_episodes": len(indices), "hash": dataset_hash(dataset, indices)}


def env_summary(config: EnvConfig) -> dict:
    s, t = config.sensor, config.task
    return {"resolution": [s.width, s.height], "hfov": s.hfov, "max_steps": t.max_steps,
            "success_distance": t.success_distance}


def env_dict(config: EnvConfig) -> dict:
    """The sensor and task settings that can change results (optional sensor switches excluded)."""
    sensor = {k: v for k, v in asdict(config.sensor).items() if k not in OPTIONAL_SENSORS}
    return {"sensor": sensor, "task": asdict(config.task)}


def env_config_from_header(header: dict, **sensor_switches) -> EnvConfig:
    """The EnvConfig an evaluation ran with (for replays), with optional sensors switched on."""
    from beyond.config import from_dict

    env = header["env"]
    cfg = from_dict(EnvConfig, {"sensor": dict(env["sensor"]), "task": dict(env["task"])}, "env")
    return replace(cfg, sensor=replace(cfg.sensor, **sensor_switches))


def with_sensors(config: EnvConfig, sensors) -> EnvConfig:
    """``config`` with the optional sensors ``sensors`` switched on (unknown names: ValueError)."""
    on = {}
    for name in sensors:
        if name in STANDARD_SENSORS:
            continue
        if name not in OPTIONAL_SENSORS:
            raise ValueError(f"unknown sensor {name!r}; optional sensors are {', '.join(OPTIONAL_SENSORS)}")
        on[name] = True
    return replace(config, sensor=replace(config.sensor, **on)) if on else config


def make_header(agent: str, seed: int, dataset: dict, config: EnvConfig, shard,
                agent_config: AgentConfig | None = None) -> dict:
    record = agent_record(agent, agent_config)
    return {"kind": "header", "version": FORMAT_VERSION, "agent": record["label"], "agent_config": record,
            "seed": int(seed), "dataset": dataset, "config": env_summary(config), "env": env_dict(config),
            "shard": list(shard) if shard is not None else None}


def agent_config_from_header(header: dict) -> tuple[str, AgentConfig]:
    """(base name, AgentConfig) of the agent a results file was recorded with (for replays)."""
    from beyond.config import from_dict

    record = header.get("agent_config")
    if not isinstance(record, dict) or "name" not in record or "config" not in record:
        raise ValueError("the results header has no agent config (a file of format version < 3): its agent "
                         "cannot be rebuilt")
    return record["name"], from_dict(AgentConfig, dict(record["config"]), "agent")


def _comparable_agent(record) -> dict | None:
    """An agent record without what may change for the same agent (the weights' paths)."""
    if not isinstance(record, dict):
        return record
    config = {k: v for k, v in (record.get("config") or {}).items()}
    for key in ("perception", "local_planner", "global_policy", "ddppo"):
        if isinstance(config.get(key), dict) and config[key].get("weights") not in ("shipped", "prior"):
            config[key] = {**config[key], "weights": "<file>"}
    weights = {part: (w.get("sha256") if isinstance(w, dict) else w)
               for part, w in (record.get("weights") or {}).items()}
    return {"name": record.get("name"), "config": config, "weights_sha256": weights}


def _diff(a, b, prefix=""):
    """Dotted keys where two JSON-like values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in list(a) + [k for k in b if k not in a]:
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    if isinstance(a, float) and isinstance(b, (int, float)) or isinstance(b, float) and isinstance(a, (int, float)):
        return [] if float(a) == float(b) else [(prefix[:-1], a, b)]
    return [] if a == b else [(prefix[:-1], a, b)]


def check_header(found: dict, expected: dict, path) -> None:
    """ValueError naming every difference between the file's header and this evaluation's."""
    problems = []
    if found.get("version") != expected["version"]:
        problems.append(("version", found.get("version"), expected["version"]))
    for key in ("agent", "seed", "shard"):
        problems += _diff({key: found.get(key)}, {key: expected[key]})
    problems += _diff({"agent_config": _comparable_agent(found.get("agent_config"))},
                      {"agent_config": _comparable_agent(expected["agent_config"])})
    ds_found, ds_exp = found.get("dataset") or {}, expected["dataset"]
    # Not the path (a moved copy of the file is the same dataset), nor the episode count and hash:
    # a later evaluation may ask for fewer or more of the same episodes (check_records).
    problems += _diff({"dataset.split": ds_found.get("split")}, {"dataset.split": ds_exp.get("split")})
    problems += _diff({"config": found.get("config")}, {"config": expected["config"]})
    problems += _diff({"env": found.get("env")}, {"env": expected["env"]})
    if problems:
        what = "; ".join(f"{k}: {a!r} in the file, {b!r} now" for k, a, b in problems)
        kinds = sorted({k.split(".")[0] for k, _, _ in problems})
        raise ValueError(f"{path} holds results of a different evaluation (mismatched {', '.join(kinds)}: {what}); "
                         f"resume with the same settings, or use another --out / delete the file")


def check_records(records: list[dict], dataset: ObjectNavDataset, path) -> None:
    """ValueError unless every record is of the dataset's episode at its index (``episode_key``);
    records past the dataset's end (a generated dataset of fewer scenes this time) are not checked."""
    wrong = []
    for r in records:
        k = int(r["episode_index"])
        if 0 <= k < len(dataset.episodes) and r.get("episode_key") != episode_key(dataset, k):
            e = dataset.episodes[k]
            wrong.append(f"index {k} is {r['episode_id']!r} of {r.get('scene_id')} in the file, "
                         f"{e.episode_id!r} of {e.scene_id} in the dataset")
    if wrong:
        raise ValueError(f"{path} holds results of other episodes (mismatched dataset: {'; '.join(wrong[:3])}"
                         f"{f'; and {len(wrong) - 3} more' if len(wrong) > 3 else ''}); resume with the same dataset, "
                         f"or use another --out / delete the file")


# ---- the results file ---------------------------------------------------------------------------
def read_results(path: str | Path, repair: bool = False) -> tuple[dict | None, list[dict]]:
    """``(header, records)`` of a results file. A torn or corrupt *last* line (a crash mid-write)
    is ignored, and with ``repair=True`` cut off the file; a bad line elsewhere is a ValueError."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"results file {p} does not exist")
    data = p.read_bytes()
    parts = data.split(b"\n")
    lines, tail = parts[:-1], parts[-1]  # tail: bytes after the last newline (a torn write)
    objs, good_end, offset = [], 0, 0
    for i, raw in enumerate(lines):
        end = offset + len(raw) + 1
        if raw.strip():
            try:
                obj = json.loads(raw)
                if not isinstance(obj, dict):
                    raise ValueError("not a JSON object")
            except ValueError as e:
                if i == len(lines) - 1 and not tail.strip():
                    break  # a corrupt last line: redo that episode
                raise ValueError(f"{p}: line {i + 1} is not a JSON object ({e}); the results file is corrupt") from None
            objs.append(obj)
        good_end = offset = end
    if repair and good_end < len(data):
        with open(p, "r+b") as f:
            f.truncate(good_end)
    if not objs:
        return None, []
    header, records = objs[0], objs[1:]
    if header.get("kind") != "header":
        raise ValueError(f"{p} is not a beyond results file (its first line is not a header)")
    for i, r in enumerate(records):
        if r.get("kind") != "episode":
            raise ValueError(f"{p}: line {i + 2} is not an episode record")
    return header, records


def _append(f, obj: dict) -> None:
    f.write(json.dumps(obj, separators=(",", ":")) + "\n")
    f.flush()


# ---- one episode --------------------------------------------------------------------------------
def video_path(video_dir, agent: str, episode_id: str) -> Path:
    """Where ``beyond eval --video DIR`` writes the video of one episode."""
    return Path(video_dir) / agent / f"{episode_id}.mp4"


def check_replay(recorded: dict, replayed: dict) -> None:
    """ValueError unless a replayed episode took the recorded actions to the recorded metrics."""
    diffs = [f"{m}: recorded {recorded[m]!r}, replayed {replayed[m]!r}" for m in (*RECORD_METRICS, "num_steps")
             if not math.isclose(float(recorded[m]), float(replayed[m]), rel_tol=1e-9, abs_tol=1e-9)]
    if recorded.get("actions") != replayed["actions"]:
        diffs.append("the actions differ")
    if diffs:
        raise ValueError(f"replay of episode {recorded['episode_id']} (index {recorded['episode_index']}) differs from "
                         f"its record (non-deterministic agent, or another config): " + "; ".join(diffs))


class EpisodeRunner:
    """An environment and the agent factory of one process (the parent or a pool worker)."""

    def __init__(self, agent: str, env_config: EnvConfig, dataset: ObjectNavDataset, seed: int = 0,
                 video_dir: str | None = None, fps: int = 8, agent_config: AgentConfig | None = None,
                 video_label: str | None = None, video_episodes=None):
        from beyond.sim.env import ObjectNavEnv

        self.agent_name, self.agent_config = resolve_agent(agent, agent_config)
        self.seed = int(seed)
        self.video_label = video_label or self.agent_name  # the folder of its videos
        self.agent_env = env_config  # what the agents are built for (the optional sensor switches aside)
        probe = self.build(seed)
        self.agent_sensors = frozenset(probe.required_sensors)
        # The ground-truth categories are always rendered (a lookup of the instance ids the renderer
        # makes anyway) for videos and for the failure analysis; agents that do not ask never see them.
        cfg = with_sensors(with_sensors(env_config, self.agent_sensors), {"semantic_category"})
        self.visible = STANDARD_SENSORS | self.agent_sensors
        self.env = ObjectNavEnv(cfg, dataset=dataset)
        self.video_dir = Path(video_dir) if video_dir is not None else None
        self.video_episodes = None if video_episodes is None else frozenset(int(k) for k in video_episodes)
        self.fps = fps

    def _agent_obs(self, obs: dict) -> dict:
        return {k: v for k, v in obs.items() if k in self.visible}

    def build(self, seed: int):
        """A fresh agent of this runner's name and config."""
        return build_agent(self.agent_name, seed, self.agent_env, self.agent_config)

    def video_path(self, episode_id: str) -> Path:
        return video_path(self.video_dir, self.video_label, episode_id)

    def run(self, k: int) -> dict:
        from beyond.eval.video import EpisodeVideo, safe_debug_state

        env = self.env
        aseed = episode_seed(self.seed, k)
        agent = self.build(aseed)
        t0 = time.perf_counter()
        agent.reset()
        obs, info = env.reset(options={"episode_index": int(k)})
        if isinstance(agent, GroundTruthAgent):
            agent.bind_ground_truth(env.task)
        video = None
        if self.video_dir is not None and (self.video_episodes is None or int(k) in self.video_episodes):
            # Written under a temporary name and renamed when complete: a video file that exists
            # is a whole episode (resumed evaluations rely on that to decide what to replay).
            final = self.video_path(info["episode_id"])
            partial = final.with_name(final.stem + ".part" + final.suffix)
            video = EpisodeVideo(partial, env, self.fps)
            video.add(obs, safe_debug_state(agent), info)
        actions: list[int] = []
        # The first step after which the target was in view and within reach by the ground-truth
        # stop rule (the chances the agent had to STOP right; for the stop decision's recall)
        chance = StopRule(StopRuleConfig(), env.config.sensor)

        def in_reach(o) -> bool:
            return chance.should_stop(o["depth"], np.asarray(o["semantic_category"])[..., 0],
                                      int(np.asarray(o["objectgoal"]).reshape(-1)[0]), env.task.agent_state.pitch)

        first_chance = 0 if in_reach(obs) else None
        target = int(np.asarray(obs["objectgoal"]).reshape(-1)[0])
        in_view = labelled = 0  # frames with the target in view, and those the agent's labels named it in
        has_labels = False
        # (position, collisions) of the last STUCK_WINDOW steps, for the failure analysis
        trail = deque([(np.array(env.task.agent_state.position, dtype=np.float64), 0)], maxlen=STUCK_WINDOW + 1)
        complete = False
        try:
            done = False
            while not done:
                action = parse_action(agent.act(self._agent_obs(obs))["action"])
                seen, named = target_sight(obs["semantic_category"], getattr(agent, "last_labels", None), target)
                in_view += seen
                labelled += bool(named)
                has_labels |= named is not None
                obs, _, term, trunc, info = env.step(action)
                actions.append(action)
                if first_chance is None and not (term or trunc) and in_reach(obs):
                    first_chance = len(actions)
                trail.append((np.array(env.task.agent_state.position, dtype=np.float64), int(info["num_collisions"])))
                if video is not None:
                    video.add(obs, safe_debug_state(agent), info)
                done = term or trunc
            if video is not None:
                video.end_episode(info)
            complete = True
        finally:
            if video is not None:
                video.close()
                if complete:
                    os.replace(partial, final)
                else:
                    partial.unlink(missing_ok=True)
        rec = {"kind": "episode", "episode_id": info["episode_id"], "episode_index": int(k),
               "episode_key": episode_key(env.dataset, k), "scene_id": info["scene_id"],
               "object_category": info["object_category"]}
        for m in RECORD_METRICS:
            rec[m] = float(info[m])
        rec.update(num_steps=int(info["num_steps"]), num_collisions=int(info["num_collisions"]),
                   time_s=time.perf_counter() - t0, agent_seed=aseed, actions=actions, first_chance=first_chance,
                   failure=None if info["success"] else failure_of(actions, obs, trail, info, agent,
                                                                   (in_view, labelled if has_labels else None)))
        vetoed = getattr(agent, "vetoed_stops", 0)
        if vetoed:  # STOPs a stop check turned down in this episode
            rec["vetoed_stops"] = int(vetoed)
        unconfirmed = getattr(agent, "unconfirmed_stops", 0)
        if unconfirmed:  # STOPs a second view did not confirm (agent.perception.confirm_stop)
            rec["unconfirmed_stops"] = int(unconfirmed)
        mode = stop_mode(actions, agent)
        if mode is not None:
            rec["stop_mode"] = mode
        return rec


def stop_mode(actions: list[int], agent) -> str | None:
    """How an episode's STOP came about when not by the stop rule on the frame: "last_step" (a
    mapped target within reach on the episode's last step, ``ModularAgentConfig.last_step_stop``),
    else None."""
    if not actions or actions[-1] != STOP:
        return None
    evidence = getattr(agent, "stop_evidence", None) or {}
    return "last_step" if evidence.get("last_step") else None


STUCK_WINDOW, STUCK_DISTANCE = 100, 1.0  # a time-out is "stuck" under 1 m from where it was 100 steps before
# The target is in view in a frame when its pixels are at least SEEN_SHARE of the frame (ground
# truth), and the agent labelled it there when its own labels give the target to at least
# LABELLED_SHARE of those pixels.
SEEN_SHARE, LABELLED_SHARE = 0.005, 0.3


def target_sight(semantic, labels, target: int) -> tuple[bool, bool | None]:
    """(whether the target is in view in a frame by its ground-truth categories ``semantic``,
    whether the agent's ``labels`` of the frame named it there: None without labels, False when
    it is not in view). For the failure analysis only."""
    truth = np.asarray(semantic).reshape(np.shape(semantic)[:2]) == target
    n = int(np.count_nonzero(truth))
    seen = n >= SEEN_SHARE * truth.size and n > 0
    if labels is None:
        return seen, None
    if not seen:
        return False, False
    return True, int(np.count_nonzero(np.asarray(labels)[truth] == target)) >= LABELLED_SHARE * n


def failure_of(actions: list[int], obs: dict, trail: list, info: dict, agent, sight=None) -> dict:
    """What ended an episode without success (ground truth, for analysis only: never an agent's input):

    - ``{"kind": "wrong_stop", "target", "distance_to_goal", "pixels", "frame_pixels", "confidence",
      "true": {category or "none": pixels}}``: STOP called away from every goal view point; the
      pixels are those that fired the stop rule (``agent.stop_evidence``: after the map's votes,
      and before them), ``confidence`` the network's mean probability over them (None for ground
      truth), ``true`` the ground-truth categories under them;
    - ``{"kind": "timeout", "mode": "stuck" | "exploring", "moved", "collisions"[, "target_in_view",
      "target_labelled"]}``: the step limit, with the agent's distance from where it was
      ``STUCK_WINDOW`` steps before the end and its collisions since (stuck: it moved less than
      ``STUCK_DISTANCE``) and, given ``sight`` (frames with the target in view, frames in which the
      agent's labels named it or None for an agent without labels; ``target_sight``), those counts."""
    from beyond.sim.categories import CATEGORY_NAMES

    if actions and actions[-1] == STOP:
        evidence = getattr(agent, "stop_evidence", None) or {}
        true: dict[str, int] = {}
        mask = evidence.get("mask")
        if mask is not None and "semantic_category" in obs:
            labels = np.asarray(obs["semantic_category"]).reshape(mask.shape)[mask]
            ids, counts = np.unique(labels, return_counts=True)
            true = {(CATEGORY_NAMES[i] if 0 <= i < len(CATEGORY_NAMES) else "none"): int(n)
                    for i, n in sorted(zip(ids.tolist(), counts.tolist()), key=lambda x: -x[1])}
        return {"kind": "wrong_stop", "target": info["object_category"],
                "distance_to_goal": float(info["distance_to_goal"]), "pixels": int(evidence.get("pixels", 0)),
                "frame_pixels": int(evidence.get("frame_pixels", 0)), "confidence": evidence.get("confidence"),
                "true": true}
    then, collisions_then = trail[max(0, len(trail) - 1 - STUCK_WINDOW)]  # the window's first, or the start
    now, collisions_now = trail[-1]
    moved = float(np.hypot(now[0] - then[0], now[2] - then[2]))
    out = {"kind": "timeout", "mode": "stuck" if moved < STUCK_DISTANCE else "exploring", "moved": moved,
           "collisions": collisions_now - collisions_then}
    if sight is not None:
        out["target_in_view"], out["target_labelled"] = int(sight[0]), None if sight[1] is None else int(sight[1])
    return out


def replay_episode(header: dict, record: dict, dataset: ObjectNavDataset, on_step) -> dict:
    """Runs a recorded episode again with its agent, rebuilt from the header (its config, its
    weights, the episode's seed) in the recorded environment with the ``semantic_category``
    sensor on for pictures (hidden from agents that do not ask for it), calling
    ``on_step(t, obs, debug_state, info, env)`` after the reset (t = 0) and after every step.
    Returns the last info. A weights file whose SHA-256 differs from the header's, or an action
    that differs from the record, is a ValueError."""
    from beyond.eval.video import safe_debug_state
    from beyond.sim.env import ObjectNavEnv

    name, agent_config = agent_config_from_header(header)
    found = {part: w.get("sha256") for part, w in (header["agent_config"].get("weights") or {}).items()}
    now = {part: w["sha256"] for part, w in agent_record(name, agent_config)["weights"].items()}
    if found != now:
        raise ValueError(f"the agent's weights changed since the evaluation (SHA-256 {found} in the header, {now} "
                         f"now): its episodes cannot be replayed")
    env_config = env_config_from_header(header)
    agent = build_agent(name, int(record["agent_seed"]), env_config, agent_config)
    visible = STANDARD_SENSORS | frozenset(agent.required_sensors)
    env = ObjectNavEnv(with_sensors(with_sensors(env_config, agent.required_sensors), {"semantic_category"}),
                       dataset=dataset)
    agent.reset()
    obs, info = env.reset(options={"episode_index": int(record["episode_index"])})
    if info["episode_id"] != record["episode_id"]:
        raise ValueError(f"episode index {record['episode_index']} is {info['episode_id']!r} in the dataset, "
                         f"not {record['episode_id']!r}")
    if isinstance(agent, GroundTruthAgent):
        agent.bind_ground_truth(env.task)
    on_step(0, obs, safe_debug_state(agent), info, env)
    actions, done = [], False
    while not done:
        action = parse_action(agent.act({k: v for k, v in obs.items() if k in visible})["action"])
        t = len(actions)
        if t >= len(record["actions"]) or action != int(record["actions"][t]):
            was = record["actions"][t] if t < len(record["actions"]) else "the episode's end"
            raise ValueError(f"replay of episode {record['episode_id']} took action {action} at step {t + 1}, the "
                             f"record {was} (non-deterministic agent, or another config)")
        obs, _, term, trunc, info = env.step(action)
        actions.append(action)
        done = term or trunc
        on_step(len(actions), obs, safe_debug_state(agent), info, env)
    check_replay(record, {**{m: info[m] for m in RECORD_METRICS}, "num_steps": info["num_steps"], "actions": actions,
                          "episode_id": record["episode_id"], "episode_index": record["episode_index"]})
    return info


_WORKER: EpisodeRunner | None = None
_WORKER_ERROR: BaseException | None = None


def _worker_init(kwargs: dict) -> None:
    global _WORKER, _WORKER_ERROR
    import torch

    torch.set_num_threads(1)  # one process per core: intra-op threads would only oversubscribe
    try:
        _WORKER = EpisodeRunner(**kwargs)
    except Exception as e:  # noqa: BLE001 - reported by the first task, with its message
        _WORKER_ERROR = e


def _worker_run(k: int) -> dict:
    if _WORKER_ERROR is not None:
        raise _WORKER_ERROR
    return _WORKER.run(k)


# ---- the evaluation -----------------------------------------------------------------------------
@dataclass
class EvalResult:
    path: Path
    header: dict
    records: list[dict]  # every record in the file, sorted by episode index
    evaluated: list[int]  # the episode indices run by this call
    skipped: int  # already in the file
    replayed: list[int]  # episodes already in the file, run again (and checked) for their videos


def parse_shard(text: str | None) -> tuple[int, int] | None:
    """'i/n' -> (i, n) with 0 <= i < n."""
    if text is None:
        return None
    try:
        a, b = text.split("/")
        i, n = int(a), int(b)
    except ValueError:
        raise ValueError(f"invalid shard {text!r}; expected i/n, e.g. 0/4") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"invalid shard {text!r}: need 0 <= i < n")
    return i, n


def shard_indices(indices, shard) -> list[int]:
    """The episodes k of ``indices`` with k % n == i."""
    if shard is None:
        return list(indices)
    i, n = shard
    return [k for k in indices if k % n == i]


def evaluate(agent: str, dataset: ObjectNavDataset, env_config: EnvConfig, out: str | Path, *,
             indices=None, identity: dict | None = None, shard=None, workers: int = 1, seed: int = 0,
             video_dir: str | None = None, max_episodes: int | None = None, progress: bool = True,
             fps: int = 8, agent_config: AgentConfig | None = None, video_episodes: int | None = None) -> EvalResult:
    """Evaluate ``agent`` (a name with optional suffixes) with ``agent_config`` (the agents'
    options, ``AgentConfig``) on ``dataset`` episodes ``indices`` (default: all), appending to the
    results file ``out`` and resuming it if it exists.

    ``shard`` (i, n) keeps the indices k with k % n == i; ``workers`` > 1 runs episodes in a
    process pool (spawn: each worker builds its own env and agents); ``max_episodes`` stops after
    that many newly evaluated episodes (an interruption on purpose, for tests and budgets).
    With ``video_dir``, every episode asked for (the first ``video_episodes`` of them, when given)
    gets its video, in ``video_dir/<agent label>/``: an episode whose result was already in the
    file and whose video is missing is run again (agents are seeded per episode, so the replay is
    exact; a replay that differs from the record is a ValueError).
    """
    build_agent(agent, seed, env_config, agent_config)  # unknown names, bad weights: fail before any file
    if video_episodes is not None and video_episodes < 0:
        raise ValueError(f"video_episodes must be >= 0, got {video_episodes}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    indices = list(range(len(dataset.episodes))) if indices is None else [int(k) for k in indices]
    for k in indices:
        if not 0 <= k < len(dataset.episodes):
            raise ValueError(f"episode index {k} outside 0..{len(dataset.episodes) - 1}")
    if shard is not None:
        shard = parse_shard(shard) if isinstance(shard, str) else parse_shard(f"{shard[0]}/{shard[1]}")
    identity = identity or dataset_identity(dataset, indices)
    header = make_header(agent, seed, identity, env_config, shard, agent_config)
    label = header["agent"]
    filmed = shard_indices(indices, shard) if video_dir is not None else []
    filmed = set(filmed if video_episodes is None else filmed[:video_episodes])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    existed = out.exists()
    evaluated: list[int] = []
    with open(out, "a") as f:
        _lock(f, out)
        found, records = read_results(out, repair=True) if existed else (None, [])
        if found is not None:
            check_header(found, header, out)
            check_records(records, dataset, out)
        done = {int(r["episode_index"]) for r in records}
        todo = [k for k in shard_indices(indices, shard) if k not in done]
        skipped = len(shard_indices(indices, shard)) - len(todo)
        if max_episodes is not None:
            todo = todo[:max(0, int(max_episodes))]
        recorded = {int(r["episode_index"]): r for r in records}
        replays = [k for k in shard_indices(indices, shard) if k in filmed and k in recorded
                   and not video_path(video_dir, label, recorded[k]["episode_id"]).is_file()]
        if found is None:
            f.seek(0)
            f.truncate()
            _append(f, header)
        from tqdm import tqdm

        kwargs = {"agent": agent, "env_config": env_config, "dataset": dataset, "seed": seed,
                  "video_dir": str(video_dir) if video_dir is not None else None, "fps": fps,
                  "agent_config": agent_config, "video_label": label,
                  "video_episodes": sorted(filmed) if video_dir is not None else None}
        if replays:
            bar = tqdm(total=len(replays), desc=f"videos of resumed {label} episodes", unit="ep", disable=not progress)
            try:
                for rec in _results(kwargs, replays, workers):
                    check_replay(recorded[rec["episode_index"]], rec)
                    bar.update(1)
            finally:
                bar.close()
        if todo:
            bar = tqdm(total=len(todo), desc=f"eval {label}", unit="ep", disable=not progress)
            try:
                for rec in _results(kwargs, todo, workers):
                    _append(f, rec)
                    records.append(rec)
                    evaluated.append(rec["episode_index"])
                    bar.update(1)
                    bar.set_postfix(success=f"{np.mean([r['success'] for r in records]):.2f}",
                                    spl=f"{np.mean([r['spl'] for r in records]):.2f}")
            finally:
                bar.close()
    # Keep one record per episode (the first), restricted to this evaluation's episodes.
    wanted = set(shard_indices(indices, shard))
    unique: dict[int, dict] = {}
    for r in records:
        k = int(r["episode_index"])
        if k in wanted and k not in unique:
            unique[k] = r
    return EvalResult(out, header, [unique[k] for k in sorted(unique)], evaluated, skipped, replays)


def _lock(f, path) -> None:
    """An exclusive, non-blocking lock on the open results file: two runs never append to one file."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        return
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise ValueError(f"{path} is being written by another evaluation (locked); wait for it or use another "
                         f"--out") from None


def _results(kwargs: dict, todo: list[int], workers: int):
    """Records of the ``todo`` episodes, in completion order."""
    if workers == 1 or len(todo) == 1:
        runner = EpisodeRunner(**kwargs)
        for k in todo:
            yield runner.run(k)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: workers start clean (no inherited threads or locks of numba, torch, tqdm);
    # scripts that call evaluate(workers>1) need the usual `if __name__ == "__main__":` guard.
    pool = ProcessPoolExecutor(min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                               initializer=_worker_init, initargs=(kwargs,))
    try:
        futures = [pool.submit(_worker_run, k) for k in todo]
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# ---- datasets for the command line --------------------------------------------------------------
def eval_dataset(env_config: EnvConfig, split: str | None = None, episodes: int | None = None,
                 dataset_path: str | None = None) -> tuple[ObjectNavDataset, list[int], dict]:
    """The dataset, the evaluated indices (the first ``episodes``) and their identity: from
    ``dataset_path``, or generated from the config's episode settings for ``split``."""
    from beyond.sim.env import generated_dataset

    if episodes is not None and episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    if dataset_path is not None:
        dataset = ObjectNavDataset.load(dataset_path)
        if split is not None:
            _check_split(dataset, split, dataset_path)
        generated = None
    else:
        split = split or env_config.episodes.split
        cfg = replace(env_config.episodes, split=split)
        if episodes is not None:
            cfg = replace(cfg, num_scenes=max(1, math.ceil(episodes / cfg.episodes_per_scene)))
        dataset = generated_dataset(cfg)
        generated = asdict(cfg)
        generated["categories"] = list(generated["categories"])
    if not dataset.episodes:
        raise ValueError(f"{dataset_path or 'the generated dataset'} holds no episodes: nothing to evaluate")
    n = len(dataset.episodes) if episodes is None else min(episodes, len(dataset.episodes))
    indices = list(range(n))
    return dataset, indices, dataset_identity(dataset, indices, dataset_path, split, generated)


def _check_split(dataset: ObjectNavDataset, split: str, path) -> None:
    from beyond.sim.dataset import scene_seed
    from beyond.sim.splits import SPLITS, split_of_seed

    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    for sid in dataset.scene_ids():
        try:
            s = split_of_seed(scene_seed(sid))
        except ValueError:
            continue  # not a procedural scene: its split is unknown
        if s is not None and s != split:
            raise ValueError(f"{path} holds scene {sid} of split {s!r}, not {split!r}")


def dataset_from_header(header: dict, dataset_path: str | None = None) -> tuple[ObjectNavDataset, int]:
    """The dataset an evaluation ran on (its file, or regenerated) and its episode count,
    checked against the header's hash."""
    from beyond.config import from_dict
    from beyond.sim.config import EpisodeConfig
    from beyond.sim.env import generated_dataset

    ds = header.get("dataset") or {}
    path = dataset_path or ds.get("path")
    if path:
        dataset = ObjectNavDataset.load(path)
    elif ds.get("generated"):
        dataset = generated_dataset(from_dict(EpisodeConfig, dict(ds["generated"]), "episodes"))
    else:
        raise ValueError("the results header names no dataset; pass --dataset")
    n = int(ds.get("num_episodes", len(dataset.episodes)))
    if n > len(dataset.episodes) or dataset_hash(dataset, range(n)) != ds.get("hash"):
        raise ValueError(f"dataset {path or 'generated from the header'} is not the one the results were recorded on "
                         f"(episode hash differs)")
    return dataset, n


__all__ = ["EpisodeRunner", "EvalResult", "agent_config_from_header", "check_header", "dataset_from_header",
           "dataset_identity", "env_config_from_header", "episode_seed", "eval_dataset", "evaluate", "make_header",
           "parse_shard", "read_results", "replay_episode", "shard_indices"]
