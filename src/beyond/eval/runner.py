"""Evaluating agents on episode datasets, the Habitat way (SPEC.md section 4), resumably.

For each episode index k: a fresh agent ``build_agent(name, episode_seed(seed, k), env_config)``,
``agent.reset()``, ``obs, info = env.reset(options={"episode_index": k})``, then for a
``GroundTruthAgent`` ``agent.bind_ground_truth(env.task)``, then
``obs, r, term, trunc, info = env.step(agent.act(obs)["action"])`` until ``term or trunc``.
The agent sees only the standard sensors plus the ones it lists in ``required_sensors`` (the
``semantic`` sensor switched on for videos is hidden from it), so videos never change results.
Because every episode gets its own agent, seeded from the episode index, results are the same
whatever the number of workers, the shard or the order in which episodes run or resume.

Results file (JSON lines, one object per line, flushed per line):

- line 1, the header: ``{"kind": "header", "version": 1, "agent", "seed", "dataset": {"path",
  "split", "generated", "num_episodes", "hash"}, "config": {"resolution", "hfov", "max_steps",
  "success_distance"}, "env": {"sensor": {...}, "task": {...}}, "shard": [i, n] | null}``;
- then one record per finished episode, in completion order: ``{"kind": "episode",
  "episode_id", "episode_index", "scene_id", "object_category", "success", "spl", "softspl",
  "distance_to_goal", "num_steps", "num_collisions", "time_s", "agent_seed", "actions": [...]}``.

Re-running the same evaluation on an existing file resumes it: the header must match (agent,
seed, dataset identity, config, shard; otherwise a ``ValueError`` names what differs), finished
episodes are skipped and a torn last line (a crash mid-write) is dropped and redone.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from beyond.agents.base import GroundTruthAgent
from beyond.agents.factory import build_agent
from beyond.sim.config import EnvConfig
from beyond.sim.dataset import ObjectNavDataset
from beyond.sim.actions import parse_action

FORMAT_VERSION = 1
STANDARD_SENSORS = frozenset({"rgb", "depth", "objectgoal", "gps", "compass"})
OPTIONAL_SENSORS = ("semantic", "semantic_category")  # boolean switches of SensorConfig
RECORD_METRICS = ("success", "spl", "softspl", "distance_to_goal")


# ---- identities -------------------------------------------------------------------------------
def episode_seed(seed: int, episode_index: int) -> int:
    """The agent seed of one episode: a stable hash of (base seed, episode index)."""
    return int(np.random.SeedSequence([int(seed), int(episode_index)]).generate_state(1, np.uint32)[0])


def dataset_hash(dataset: ObjectNavDataset, indices) -> str:
    """SHA-256 (first 16 hex digits) over the ids, scenes, categories and starts of the episodes."""
    h = hashlib.sha256()
    for k in indices:
        e = dataset.episodes[k]
        h.update(json.dumps([e.episode_id, e.scene_id, e.object_category, list(e.start_position),
                             list(e.start_rotation)]).encode())
    return h.hexdigest()[:16]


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


def make_header(agent: str, seed: int, dataset: dict, config: EnvConfig, shard) -> dict:
    return {"kind": "header", "version": FORMAT_VERSION, "agent": agent, "seed": int(seed), "dataset": dataset,
            "config": env_summary(config), "env": env_dict(config),
            "shard": list(shard) if shard is not None else None}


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
    ds_found, ds_exp = found.get("dataset") or {}, expected["dataset"]
    for key in ("split", "num_episodes", "hash"):  # not the path: a moved copy of the file is the same dataset
        problems += _diff({f"dataset.{key}": ds_found.get(key)}, {f"dataset.{key}": ds_exp.get(key)})
    problems += _diff({"config": found.get("config")}, {"config": expected["config"]})
    problems += _diff({"env": found.get("env")}, {"env": expected["env"]})
    if problems:
        what = "; ".join(f"{k}: {a!r} in the file, {b!r} now" for k, a, b in problems)
        kinds = sorted({k.split(".")[0] for k, _, _ in problems})
        raise ValueError(f"{path} holds results of a different evaluation (mismatched {', '.join(kinds)}: {what}); "
                         f"resume with the same settings, or use another --out / delete the file")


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
class EpisodeRunner:
    """An environment and the agent factory of one process (the parent or a pool worker)."""

    def __init__(self, agent: str, env_config: EnvConfig, dataset: ObjectNavDataset, seed: int = 0,
                 video_dir: str | None = None, fps: int = 8):
        from beyond.sim.env import ObjectNavEnv

        self.agent_name, self.seed = agent, int(seed)
        self.agent_env = env_config  # what the agents are built for (the optional sensor switches aside)
        probe = build_agent(agent, seed, env_config)
        self.agent_sensors = frozenset(probe.required_sensors)
        cfg = with_sensors(env_config, self.agent_sensors)
        if video_dir is not None:
            cfg = with_sensors(cfg, {"semantic"})
        self.visible = STANDARD_SENSORS | self.agent_sensors
        self.env = ObjectNavEnv(cfg, dataset=dataset)
        self.video_dir = Path(video_dir) if video_dir is not None else None
        self.fps = fps

    def _agent_obs(self, obs: dict) -> dict:
        return {k: v for k, v in obs.items() if k in self.visible}

    def video_path(self, episode_id: str) -> Path:
        return self.video_dir / self.agent_name / f"{episode_id}.mp4"

    def run(self, k: int) -> dict:
        from beyond.eval.video import EpisodeVideo, safe_debug_state

        env = self.env
        aseed = episode_seed(self.seed, k)
        agent = build_agent(self.agent_name, aseed, self.agent_env)
        t0 = time.perf_counter()
        agent.reset()
        obs, info = env.reset(options={"episode_index": int(k)})
        if isinstance(agent, GroundTruthAgent):
            agent.bind_ground_truth(env.task)
        video = None
        if self.video_dir is not None:
            video = EpisodeVideo(self.video_path(info["episode_id"]), env, self.fps)
            video.add(obs, safe_debug_state(agent))
        actions: list[int] = []
        try:
            done = False
            while not done:
                action = parse_action(agent.act(self._agent_obs(obs))["action"])
                obs, _, term, trunc, info = env.step(action)
                actions.append(action)
                if video is not None:
                    video.add(obs, safe_debug_state(agent))
                done = term or trunc
        finally:
            if video is not None:
                video.close()
        rec = {"kind": "episode", "episode_id": info["episode_id"], "episode_index": int(k),
               "scene_id": info["scene_id"], "object_category": info["object_category"]}
        for m in RECORD_METRICS:
            rec[m] = float(info[m])
        rec.update(num_steps=int(info["num_steps"]), num_collisions=int(info["num_collisions"]),
                   time_s=time.perf_counter() - t0, agent_seed=aseed, actions=actions)
        return rec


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
             fps: int = 8) -> EvalResult:
    """Evaluate ``agent`` (a factory name) on ``dataset`` episodes ``indices`` (default: all),
    appending to the results file ``out`` and resuming it if it exists.

    ``shard`` (i, n) keeps the indices k with k % n == i; ``workers`` > 1 runs episodes in a
    process pool (spawn: each worker builds its own env and agents); ``max_episodes`` stops after
    that many newly evaluated episodes (an interruption on purpose, for tests and budgets).
    """
    build_agent(agent, seed, env_config)  # unknown names fail here, before any file is touched
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    indices = list(range(len(dataset.episodes))) if indices is None else [int(k) for k in indices]
    for k in indices:
        if not 0 <= k < len(dataset.episodes):
            raise ValueError(f"episode index {k} outside 0..{len(dataset.episodes) - 1}")
    if shard is not None:
        shard = parse_shard(shard) if isinstance(shard, str) else parse_shard(f"{shard[0]}/{shard[1]}")
    identity = identity or dataset_identity(dataset, indices)
    header = make_header(agent, seed, identity, env_config, shard)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)

    existed = out.exists()
    evaluated: list[int] = []
    with open(out, "a") as f:
        _lock(f, out)
        found, records = read_results(out, repair=True) if existed else (None, [])
        if found is not None:
            check_header(found, header, out)
        done = {int(r["episode_index"]) for r in records}
        todo = [k for k in shard_indices(indices, shard) if k not in done]
        skipped = len(shard_indices(indices, shard)) - len(todo)
        if max_episodes is not None:
            todo = todo[:max(0, int(max_episodes))]
        if found is None:
            f.seek(0)
            f.truncate()
            _append(f, header)
        if todo:
            from tqdm import tqdm

            bar = tqdm(total=len(todo), desc=f"eval {agent}", unit="ep", disable=not progress)
            kwargs = {"agent": agent, "env_config": env_config, "dataset": dataset, "seed": seed,
                      "video_dir": str(video_dir) if video_dir is not None else None, "fps": fps}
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
    return EvalResult(out, header, [unique[k] for k in sorted(unique)], evaluated, skipped)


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


__all__ = ["EpisodeRunner", "EvalResult", "check_header", "dataset_from_header", "dataset_identity",
           "env_config_from_header", "episode_seed", "eval_dataset", "evaluate", "make_header", "parse_shard",
           "read_results", "shard_indices"]
