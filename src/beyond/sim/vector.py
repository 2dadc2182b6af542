"""Native batched environments: N tasks in one process, stepped together.

``BatchedEnv(envs, threads)`` is a ``gymnasium.vector.VectorEnv`` over any sub-environments with
the same spaces (``ObjectNavEnv``, ``PointNavEnv``, or zero-argument callables making them), with
next-step autoreset (as ``SyncVectorEnv``): after an episode ends, the following ``step`` resets
that sub-environment (its action is ignored) and returns the first observation of its next
episode with reward 0. Frames are rendered on ``threads`` worker threads: the numba kernels
release the GIL, so on a multi-core machine the sub-environments render in parallel.

``reset(seed=s)`` seeds sub-environment ``i`` from ``(s, i)`` (``sub_env_seed``), so with
``shuffle`` every sub-environment (and every trainer rank, given its own ``s``) walks its episodes
in its own order. Every ``info`` holds the sub-environments' infos as arrays (with gymnasium's
``_key`` masks) and ``info["episode"]``: the return ``r``, length ``l`` and final metrics
(``success``, ``spl``, ``softspl``, ``distance_to_goal``) of the episodes that ended at this
step, where ``info["_episode"]`` is True (0 elsewhere). With ``autoreset="same_step"`` the
observation of an ended episode is already its successor's first; its final observation is in
``info["final_obs"]`` (an object array: the sub-environment's observation dict where
``info["_final_obs"]`` is True, None elsewhere; Gymnasium's convention), for a trainer to
bootstrap a time-limit truncation from.

``BatchedObjectNavEnv(n, ...)`` and ``BatchedPointNavEnv(n, ...)``: sub-environment ``i`` gets
``dataset.shard(i, n)`` (whole scenes when there are at least ``n`` of them, else episodes
``i, i + n, ...``).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from beyond.sim.env import ObjectNavEnv, make_config, resolve_dataset

EPISODE_METRICS = ("success", "spl", "softspl", "distance_to_goal")


def sub_env_seed(seed: int, index: int) -> int:
    """The seed of sub-environment ``index`` of a batched env reset with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, np.uint32)[0])


class BatchedEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, envs, threads: int | None = None, autoreset: str = "next_step"):
        if autoreset not in ("next_step", "same_step"):
            raise ValueError(f"autoreset must be 'next_step' or 'same_step', got {autoreset!r}")
        self.autoreset = autoreset
        self.metadata = {**self.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP if autoreset == "next_step"
                         else AutoresetMode.SAME_STEP}
        envs = [e if isinstance(e, gym.Env) else e() for e in envs]
        if not envs:
            raise ValueError("BatchedEnv needs at least one sub-environment")
        first = envs[0]
        for k, e in enumerate(envs[1:], 1):
            if e.observation_space != first.observation_space or e.action_space != first.action_space:
                raise ValueError(f"sub-environment {k} has other spaces than sub-environment 0")
        self.envs = envs
        self.num_envs = len(envs)
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._pool = ThreadPoolExecutor(max_workers=threads) if (threads or 0) > 1 else None
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)
        self._returns = np.zeros(self.num_envs, dtype=np.float64)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)

    def _map(self, fn, items):
        if self._pool is None:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    def _stack(self, obs_list) -> dict:
        return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}

    def _batch_infos(self, info_list) -> dict:
        """The infos as gymnasium's ``_add_info`` batches them (arrays of the first value's type,
        ``_key`` masks), in one pass per key when every sub-environment gives the same keys."""
        keys = info_list[0].keys()
        if any(i.keys() != keys for i in info_list[1:]) or any(isinstance(v, dict) for v in info_list[0].values()):
            infos: dict = {}
            for k, info in enumerate(info_list):
                infos = self._add_info(infos, info, k)
            return infos
        infos = {}
        n = self.num_envs
        for key in keys:
            vals = [i[key] for i in info_list]
            v0 = vals[0]
            if type(v0) in (int, float, bool) or isinstance(v0, np.number):
                arr = np.array(vals, dtype=type(v0))
            elif isinstance(v0, np.ndarray):
                arr = np.stack(vals).astype(v0.dtype, copy=False)
            else:
                arr = np.empty(n, dtype=object)
                arr[:] = vals
            infos[key] = arr
            infos[f"_{key}"] = np.ones(n, dtype=np.bool_)
        return infos

    def _episode_stats(self, infos: dict, done: np.ndarray) -> None:
        stats = {"r": np.where(done, self._returns, 0.0), "l": np.where(done, self._lengths, 0)}
        for key in EPISODE_METRICS:
            if key in infos:
                stats[key] = np.where(done, infos[key], 0.0)
        infos["episode"] = stats
        infos["_episode"] = done.copy()

    def reset(self, *, seed=None, options=None):
        n = self.num_envs
        seeds = [None] * n if seed is None else [sub_env_seed(seed, i) for i in range(n)]
        results = self._map(lambda i: self.envs[i].reset(seed=seeds[i], options=options), range(n))
        self._needs_reset[:] = False
        self._returns[:] = 0.0
        self._lengths[:] = 0
        infos = self._batch_infos([info for _, info in results])
        self._episode_stats(infos, np.zeros(n, dtype=bool))
        return self._stack([o for o, _ in results]), infos

    def step(self, actions):
        actions = np.asarray(actions)
        single = self.single_action_space.shape
        if actions.shape != (self.num_envs, *single):
            raise ValueError(f"expected {self.num_envs} actions, got an array of shape {actions.shape}")
        resetting = self._needs_reset

        same_step = self.autoreset == "same_step"

        def one(i):
            env = self.envs[i]
            if resetting[i]:
                obs, info = env.reset()
                return obs, 0.0, False, False, info
            obs, reward, term, trunc, info = env.step(int(actions[i]) if not single else actions[i])
            if same_step and (term or trunc):
                # The episode's last info (its metrics) is reported, its last observation kept as
                # the final one; the observation returned is the next episode's first.
                info = {**info, "final_obs": obs}
                obs, _ = env.reset()
            return obs, reward, term, trunc, info

        results = self._map(one, range(self.num_envs))
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terms = np.array([r[2] for r in results], dtype=bool)
        truncs = np.array([r[3] for r in results], dtype=bool)
        self._returns[resetting] = 0.0
        self._lengths[resetting] = 0
        self._returns += rewards
        self._lengths += ~resetting
        done = terms | truncs
        self._needs_reset = done & (not same_step)
        final = np.empty(self.num_envs, dtype=object)
        for i, r in enumerate(results):
            final[i] = r[4].pop("final_obs", None)
        infos = self._batch_infos([r[4] for r in results])
        self._episode_stats(infos, done)
        if same_step:
            infos["final_obs"], infos["_final_obs"] = final, np.array([f is not None for f in final])
        if same_step:  # the next episode has begun already
            self._returns[done] = 0.0
            self._lengths[done] = 0
        return self._stack([r[0] for r in results]), rewards, terms, truncs, infos

    def get_state(self) -> dict:
        """Every sub-environment's ``get_state`` and the episode bookkeeping (exact resumes)."""
        return {"envs": [e.get_state() for e in self.envs], "needs_reset": self._needs_reset.tolist(),
                "returns": self._returns.tolist(), "lengths": self._lengths.tolist()}

    def set_state(self, state: dict) -> dict:
        """Restores ``get_state``'s state; returns the batched observations."""
        if len(state["envs"]) != self.num_envs:
            raise ValueError(f"state of {len(state['envs'])} sub-environments, this batch has {self.num_envs}")
        obs = self._map(lambda i: self.envs[i].set_state(state["envs"][i]), range(self.num_envs))
        self._needs_reset = np.array(state["needs_reset"], dtype=bool)
        self._returns = np.array(state["returns"], dtype=np.float64)
        self._lengths = np.array(state["lengths"], dtype=np.int64)
        return self._stack(obs)

    def close_extras(self, **kwargs):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


class BatchedObjectNavEnv(BatchedEnv):
    """N ObjectNavEnvs; sub-environment ``i`` gets ``dataset.shard(i, N)`` and, with ``shuffle``,
    walks it in its own order (with ``group_by_scene``, scene by scene and goal by goal, see
    ``DatasetEnv``: what makes training resets cheap)."""

    def __init__(self, num_envs: int, config=None, dataset=None, shuffle: bool = False, threads: int | None = None,
                 scene_dir: str | None = None, autoreset: str = "next_step", group_by_scene: bool = True):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = make_config(config)
        full = resolve_dataset(dataset, self.config)
        if not full.episodes:
            raise ValueError("the episode dataset is empty")
        envs = [ObjectNavEnv(self.config, dataset=full.shard(i, num_envs), shuffle=shuffle, scene_dir=scene_dir,
                             group_by_scene=group_by_scene) for i in range(num_envs)]
        super().__init__(envs, threads, autoreset)


class BatchedPointNavEnv(BatchedEnv):
    """N PointNavEnvs for training; sub-environment ``i`` gets ``dataset.shard(i, N)`` (whole
    scenes when the dataset has at least N, so each scene's assets are built by one sub-environment)
    and, with ``shuffle``, walks it in its own order (scene by scene, see PointNavEnv), drawn
    again after every pass."""

    def __init__(self, num_envs: int, config=None, dataset=None, shuffle: bool = False, threads: int | None = None,
                 scene_dir: str | None = None, pointnav=None, group_by_scene: bool = True,
                 autoreset: str = "next_step"):
        from beyond.sim.pointnav import PointNavEnv, make_pointnav_config, resolve_pointnav_dataset

        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = make_config(config)
        self.pointnav = make_pointnav_config(pointnav)
        full = resolve_pointnav_dataset(dataset, self.config)
        if not full.episodes:
            raise ValueError("the episode dataset is empty")
        envs = [PointNavEnv(self.config, dataset=full.shard(i, num_envs), shuffle=shuffle, scene_dir=scene_dir,
                            pointnav=self.pointnav, group_by_scene=group_by_scene) for i in range(num_envs)]
        super().__init__(envs, threads, autoreset)
