"""`beyond bench sim`: renderer frames/s, environment steps/s (single, gymnasium vector, native
batched) and navigation timings, as one JSON-able dict. Medians over repeats, one process."""

from __future__ import annotations

import os
import platform
import statistics
import time

import numpy as np


def _median_rate(fn, count: int, repeats: int) -> float:
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        rates.append(count / (time.perf_counter() - t))
    return float(statistics.median(rates))


def bench_env(resolutions=((640, 480), (128, 128)), steps: int = 200, repeats: int = 3, num_envs: int = 4) -> dict:
    """Steps/s of ObjectNavEnv, SyncVectorEnv(ObjectNavEnv) and BatchedObjectNavEnv (one thread,
    and one render thread per core) with random forward/turn actions, autoreset included."""
    import gymnasium as gym

    from beyond.sim.config import EnvConfig, EpisodeConfig, SensorConfig
    from beyond.sim.env import ObjectNavEnv, generated_dataset
    from beyond.sim.vector import BatchedObjectNavEnv

    episodes = EpisodeConfig(split="val", num_scenes=2, episodes_per_scene=8)
    dataset = generated_dataset(episodes)
    out = {}
    for w, h in resolutions:
        cfg = EnvConfig(sensor=SensorConfig(width=w, height=h), episodes=episodes)
        rng = np.random.default_rng(0)
        single = ObjectNavEnv(cfg, dataset=dataset)
        single.reset(seed=0)

        def run_single():
            for _ in range(steps):
                _, _, term, trunc, _ = single.step(int(rng.integers(1, 4)))
                if term or trunc:
                    single.reset()

        sync = gym.vector.SyncVectorEnv([lambda: ObjectNavEnv(cfg, dataset=dataset) for _ in range(num_envs)])
        sync.reset(seed=0)
        batched = BatchedObjectNavEnv(num_envs, cfg, dataset=dataset)
        batched.reset(seed=0)
        threads = max(2, os.cpu_count() or 2)
        threaded = BatchedObjectNavEnv(num_envs, cfg, dataset=dataset, threads=threads)
        threaded.reset(seed=0)
        vec_steps = max(1, steps // num_envs)

        def run_vec(v):
            def go():
                for _ in range(vec_steps):
                    v.step(rng.integers(1, 4, size=num_envs))
            return go

        run_single()  # warm-up (numba compilation, scene assets)
        res = {
            "single_steps_per_s": _median_rate(run_single, steps, repeats),
            "sync_vector_steps_per_s": _median_rate(run_vec(sync), vec_steps * num_envs, repeats),
            "batched_steps_per_s": _median_rate(run_vec(batched), vec_steps * num_envs, repeats),
            f"batched_{threads}_threads_steps_per_s": _median_rate(run_vec(threaded), vec_steps * num_envs, repeats),
        }
        res["batched_over_sync"] = res["batched_steps_per_s"] / res["sync_vector_steps_per_s"]
        out[f"{w}x{h}"] = res
        sync.close()
        batched.close()
        threaded.close()
    out["num_envs"] = num_envs
    return out


def bench_pointnav(width: int = 80, height: int = 60, num_envs: int = 8, steps: int = 250, repeats: int = 5,
                   scenes: int = 8, episodes_per_scene: int = 48, episodes_per_goal=(1, 8)) -> dict:
    """Steps/s of BatchedPointNavEnv (one thread, shuffled, LOCAL episodes of ``scenes`` train
    scenes) with random actions: uniform over STOP/MOVE_FORWARD/TURN_LEFT/TURN_RIGHT (episodes of
    ~4 steps: mostly resets, whose cost is the goal's distance field) and over the three moves only
    (500-step episodes: the step cost), for each ``episodes_per_goal`` of the dataset."""
    from beyond.sim.config import EnvConfig, SensorConfig
    from beyond.sim.pointnav import LOCAL, generate_pointnav_dataset
    from beyond.sim.vector import BatchedPointNavEnv

    cfg = EnvConfig(sensor=SensorConfig(width=width, height=height))
    out: dict = {"resolution": f"{width}x{height}", "num_envs": num_envs}
    for k in episodes_per_goal:
        ds = generate_pointnav_dataset("train", scenes, episodes_per_scene=episodes_per_scene, min_geodesic=LOCAL[0],
                                       max_geodesic=LOCAL[1], episodes_per_goal=k, progress=False)
        env = BatchedPointNavEnv(num_envs, cfg, dataset=ds, shuffle=True)
        res = {}
        for name, low in (("random_steps_per_s", 0), ("no_stop_steps_per_s", 1)):
            rng = np.random.default_rng(0)
            env.reset(seed=0)
            ended = [0]

            def go():
                for _ in range(steps):
                    _, _, term, trunc, _ = env.step(rng.integers(low, 4, size=num_envs))
                    ended[0] += int((term | trunc).sum())

            go()  # warm-up: scene assets, compilation
            ended[0] = 0
            res[name] = _median_rate(go, steps * num_envs, repeats)
            res[name.replace("steps_per_s", "episode_end_fraction")] = ended[0] / (steps * num_envs * repeats)
        env.close()
        out[f"episodes_per_goal_{k}"] = res
    return out


def bench_navigation(repeats: int = 5) -> dict:
    """Median timings of the navigation pieces on a generated val apartment."""
    from beyond.sim.apartment import generate_apartment
    from beyond.sim.navigation import NavGrid, move_forward
    from beyond.sim.oracle import GreedyOracle

    scene = generate_apartment(1_000_000).compile()
    rng = np.random.default_rng(0)

    def timed(fn, n=1):
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            for _ in range(n):
                fn()
            ts.append((time.perf_counter() - t) / n)
        return float(statistics.median(ts))

    grid = NavGrid.build(scene)
    goal = grid.sample_navigable(rng, grid.largest_component())
    field = grid.distance_field([goal])
    oracle = GreedyOracle(scene, grid, field)
    x, z = grid.sample_navigable(rng, grid.largest_component())
    move_forward(grid.rects, x, z, 0.1)
    oracle.act(x, z, 0.0)
    return {
        "grid_shape": list(grid.shape),
        "navgrid_build_ms": 1e3 * timed(lambda: NavGrid.build(scene)),
        "distance_field_ms": 1e3 * timed(lambda: grid.distance_field([goal])),
        "move_forward_us": 1e6 * timed(lambda: move_forward(grid.rects, x, z, 0.3), 2000),
        "oracle_act_us": 1e6 * timed(lambda: oracle.act(x, z, 0.3), 200),
    }


def bench_sim(frames: int = 300, quick: bool = False) -> dict:
    from beyond.sim.bench_render import bench_render

    repeats = 2 if quick else 5
    frames = min(frames, 60) if quick else frames
    result = {
        "benchmark": "sim",
        "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(),
                    "numba_threads": int(os.environ.get("NUMBA_NUM_THREADS", "0")) or None},
        "render": bench_render(frames=frames, repeats=repeats),
        "env": bench_env(steps=60 if quick else 200, repeats=repeats),
        "navigation": bench_navigation(repeats=repeats),
    }
    return result
