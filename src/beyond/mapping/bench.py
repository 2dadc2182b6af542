"""`beyond bench map`: milliseconds per ``SemanticMap.update`` on real rendered frames.

Frames (depth, ground-truth labels, gps, compass) are rendered first along a random walk through a
generated val apartment; only the updates are timed. Everything runs in the calling thread (the
map kernels are single-threaded numba), so the figures are for one core.
"""

from __future__ import annotations

import statistics
import time

import numpy as np


def _frames(width: int, height: int, count: int, seed: int = 0) -> tuple[list, object]:
    from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig
    from beyond.sim.env import ObjectNavEnv, generated_dataset

    episodes = EpisodeConfig(split="val", num_scenes=1, episodes_per_scene=2)
    cfg = EnvConfig(sensor=SensorConfig(width=width, height=height, semantic=True), episodes=episodes)
    env = ObjectNavEnv(cfg, dataset=generated_dataset(episodes))
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    frames = []
    while len(frames) < count:
        labels = env.task.assets.compiled.instance_task_id[obs["semantic"][..., 0]]  # ground-truth task ids
        frames.append((obs["depth"], labels, obs["gps"], obs["compass"]))
        # mostly forward, some turns: frames from many places and headings
        obs, _, term, trunc, _ = env.step(int(rng.choice([1, 1, 2, 3])))
        if term or trunc:
            obs, _ = env.reset()
    return frames, cfg.sensor


def bench_map(frames: int = 50, repeats: int = 5, resolutions=((640, 480), (256, 256)), strides=(1, 2),
              label_votes: bool = True) -> dict:
    """Median ms per update (median over ``repeats`` passes over ``frames`` frames, each pass on a
    fresh map) for each resolution and pixel stride (and, with ``label_votes``, stride 1 with the
    label votes of learned perception on: key suffix ``_votes``); also points drawn per update."""
    from beyond.mapping.semantic_map import MapConfig, SemanticMap

    out = {"frames": int(frames), "repeats": int(repeats), "threads": 1}
    for w, h in resolutions:
        fr, sensor = _frames(w, h, frames)
        variants = [(stride, False) for stride in strides] + ([(1, True)] if label_votes else [])
        for stride, votes in variants:
            m = SemanticMap(MapConfig(stride=stride, label_votes=votes), sensor)
            for f in fr[:2]:  # warm-up (numba compilation / cache load)
                m.update(f[0], f[1], f[2], f[3])
            per_pass, drawn = [], []
            for _ in range(repeats):
                m.reset()
                times = []
                for depth, labels, gps, compass in fr:
                    t = time.perf_counter()
                    drawn.append(m.update(depth, labels, gps, compass))
                    times.append(time.perf_counter() - t)
                per_pass.append(statistics.median(times))
            out[f"{w}x{h}_stride{stride}" + ("_votes" if votes else "")] = {
                "median_ms_per_update": 1e3 * statistics.median(per_pass),
                "max_pass_median_ms": 1e3 * max(per_pass),
                "points_per_update": float(np.mean(drawn)),
            }
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(bench_map(), indent=2))
