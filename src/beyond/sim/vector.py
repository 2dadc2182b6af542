"""A native batched ObjectNav environment: N tasks in one process, stepped together.

``BatchedObjectNavEnv`` is a ``gymnasium.vector.VectorEnv`` with next-step autoreset (as
``SyncVectorEnv``): after an episode ends, the following ``step`` resets that sub-environment
(its action is ignored) and returns the first observation of its next episode with reward 0.
Sub-environment ``i`` walks the dataset's episodes ``i, i + N, i + 2N, ...`` (shuffled per
sub-environment when ``shuffle``). Frames are rendered on ``threads`` worker threads: the numba
kernels release the GIL, so on a multi-core machine the sub-environments render in parallel.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from beyond.sim.env import ObjectNavEnv, make_config, resolve_dataset
from beyond.sim.dataset import ObjectNavDataset


class BatchedObjectNavEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, config=None, dataset=None, shuffle: bool = False, threads: int | None = None,
                 scene_dir: str | None = None):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.config = make_config(config)
        full = resolve_dataset(dataset, self.config)
        self.num_envs = num_envs
        self.envs = []
        for i in range(num_envs):
            part = full.episodes[i::num_envs] or full.episodes  # more envs than episodes: share them
            sub = ObjectNavDataset(list(part), full.goals_by_category)
            self.envs.append(ObjectNavEnv(self.config, dataset=sub, shuffle=shuffle, scene_dir=scene_dir))
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._pool = ThreadPoolExecutor(max_workers=threads) if (threads or 0) > 1 else None
        self._needs_reset = np.zeros(num_envs, dtype=bool)

    def _map(self, fn, items):
        if self._pool is None:
            return [fn(x) for x in items]
        return list(self._pool.map(fn, items))

    def _stack(self, obs_list) -> dict:
        return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}

    def reset(self, *, seed=None, options=None):
        seeds = [None] * self.num_envs if seed is None else [seed + i for i in range(self.num_envs)]
        results = self._map(lambda i: self.envs[i].reset(seed=seeds[i], options=options), range(self.num_envs))
        self._needs_reset[:] = False
        infos: dict = {}
        for i, (_, info) in enumerate(results):
            infos = self._add_info(infos, info, i)
        return self._stack([o for o, _ in results]), infos

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs,):
            raise ValueError(f"expected {self.num_envs} actions, got an array of shape {actions.shape}")

        def one(i):
            env = self.envs[i]
            if self._needs_reset[i]:
                obs, info = env.reset()
                return obs, 0.0, False, False, info
            return env.step(int(actions[i]))

        results = self._map(one, range(self.num_envs))
        rewards = np.array([r[1] for r in results], dtype=np.float64)
        terms = np.array([r[2] for r in results], dtype=bool)
        truncs = np.array([r[3] for r in results], dtype=bool)
        self._needs_reset = terms | truncs
        infos: dict = {}
        for i, r in enumerate(results):
            infos = self._add_info(infos, r[4], i)
        return self._stack([r[0] for r in results]), rewards, terms, truncs, infos

    def close_extras(self, **kwargs):
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
