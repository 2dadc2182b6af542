"""``beyond demo``: one video of the greedy ground-truth oracle over consecutive episodes.

Every episode starts with a title card (episode k/N, its id, the category, the scene) and ends
with its last frame held with its success / SPL and the running means over the episodes so far;
the frames between are those of ``EpisodeVideo`` with the ground-truth floor plan (the oracle has
no map of its own) and the goal's view points. Cards are held ``hold_s`` seconds each.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from beyond.eval.video import PANEL, EpisodeVideo

RESULT_KEYS = ("episode_id", "object_category", "success", "spl", "num_steps")


def write_demo(env_config, dataset, out_path, first_episode: int = 0, num_episodes: int = 1, fps: int = 8,
               progress: bool = True, *, height: int = PANEL, hold_s: float = 1.0) -> dict:
    """Renders the greedy oracle in episodes ``first_episode .. first_episode + num_episodes - 1``
    of ``dataset`` (an ``ObjectNavDataset``, a json.gz path, or None: generated from the config)
    into one video at ``out_path`` (.mp4, or .gif). ``env_config``: an ``EnvConfig`` or a dict;
    the ``semantic_category`` sensor is switched on for the labels panel. ``progress``: a tqdm bar over the
    steps, on stderr. Returns ``{"out", "episodes": [{episode_id, object_category, success, spl,
    num_steps}, ...], "frames"}``."""
    from beyond.sim.env import ObjectNavEnv, make_config
    from beyond.sim.oracle_rollout import oracle_for

    for name, v in (("--episode", first_episode), ("--episodes", num_episodes), ("--fps", fps)):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"{name} must be an integer, got {v!r}")
    if num_episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {num_episodes}")
    if first_episode < 0:
        raise ValueError(f"--episode must be >= 0, got {first_episode}")
    if fps < 1:
        raise ValueError(f"--fps must be >= 1, got {fps}")
    cfg = make_config(env_config)
    cfg = replace(cfg, sensor=replace(cfg.sensor, semantic_category=True))
    env = ObjectNavEnv(cfg, dataset=dataset)
    n = len(env.dataset.episodes)
    if first_episode + num_episodes > n:
        raise ValueError(f"--episode {first_episode} with --episodes {num_episodes} needs episodes {first_episode}.."
                         f"{first_episode + num_episodes - 1}, but the dataset has {n} episode{'s' if n != 1 else ''} "
                         f"(indices 0..{n - 1})")
    out = Path(out_path)
    results = []
    video = None
    bar = tqdm(total=num_episodes, desc="demo", unit="ep", disable=not progress)
    try:
        for j, k in enumerate(range(first_episode, first_episode + num_episodes)):
            obs, info = env.reset(options={"episode_index": k})
            if video is None:
                video = EpisodeVideo(out, env, fps, height=height, title=True, episode_number=1,
                                     num_episodes=num_episodes, hold_s=hold_s)
            else:
                video.start_episode(env, j + 1, num_episodes)
            oracle = oracle_for(env.task)
            video.add(obs, None, info)
            done = False
            while not done:
                s = env.task.agent_state
                obs, _, term, trunc, info = env.step(oracle.act(s.position[0], s.position[2], s.yaw))
                video.add(obs, None, info)
                done = term or trunc
                if progress and (done or info["num_steps"] % 10 == 0):
                    bar.set_postfix_str(_postfix(info, results))
            video.end_episode(info)
            results.append({key: info[key] for key in RESULT_KEYS})
            bar.set_postfix_str(_postfix(None, results), refresh=False)
            bar.update(1)
    finally:
        bar.close()
        if video is not None:
            video.close()
    return {"out": str(out), "episodes": results, "frames": video.count}


def _postfix(info, results) -> str:
    done = f"success {sum(float(r['success']) for r in results):g}/{len(results)}"
    return done if info is None else f"episode {info['episode_id']} step {info['num_steps']}, {done}"
