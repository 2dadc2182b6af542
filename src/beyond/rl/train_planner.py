"""``beyond train-planner``: the local planner (PointNav on RGB-D) trained with DD-PPO.

The paper's local planner (SPEC.md section 5), trained on exactly the agent's sensors (the
original used frozen weights of another setup, SPEC.md 6.7): PointNav episodes of the ``local``
regime (what A* hands the planner) in train scenes, frames rendered at the network's input size
(the agent's 640 x 480 frames are area-averaged to it), an optional DAgger warm start from the
greedy oracle, then PPO; the kept weights are the best by success, then SPL, on val scenes 0-9.
The loop itself is ``beyond.rl.trainer``'s; this module holds what is the planner's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import torch

from beyond.policies.planner_net import PlannerNet, PlannerNetConfig
from beyond.policies.planner_weights import save_planner
from beyond.rl.ppo import PPOConfig
from beyond.agents.base import Agent
from beyond.rl.trainer import (EPISODE_METRICS, TrainTask, check_run_config, env_config_for, mean_episode_metrics,
                               rank_share, run_config_dict, train)
from beyond.sim.pointnav_dataset import LOCAL, STANDARD

REGIMES = {"local": LOCAL, "standard": STANDARD}  # geodesic start-to-goal ranges (metres)
# Training only: half of each scene's episodes in the local range, half in the standard one (a
# fine-tune on the standard regime alone lost the local regime's SPL).
MIXED = "mixed"


@dataclass(frozen=True)
class PlannerTrainConfig:
    """Everything a run depends on (saved in its checkpoints; a resume must match it)."""

    SECTION = "train"

    total_frames: int = 2_000_000  # summed over the ranks
    num_envs: int = 8  # per rank
    rollout_steps: int = 64
    sync_frac: float = 0.6  # DD-PPO: stop collecting once this fraction of ranks is done
    width: int = 80  # training renders at the network's input size (agent frames are pooled to it)
    height: int = 60
    regime: str = "local"
    train_scenes: int = 400
    episodes_per_scene: int = 40
    val_first_scene: int = 0  # checkpoint selection on val scenes 0..val_scenes-1 (tuning set)
    val_scenes: int = 10
    val_episodes: int = 60
    eval_every: int = 50  # updates
    checkpoint_every: int = 10  # updates
    seed: int = 0
    # DAgger warm start: the first bc_frames are behaviour cloning of the greedy oracle, the envs
    # executing the oracle's action with a probability decaying linearly from 1 to 0 over them.
    bc_frames: int = 0
    bc_lr: float = 1e-3
    # Fine-tuning: the run starts from these planner weights (strictly loaded; "" = from scratch).
    init_weights: str = ""
    # Moving goals (``PointNavConfig.waypoint_*``): the pointgoal of this fraction of the training
    # and validation episodes reads a point this far along the path, as the agent's local goal.
    waypoint_lookahead: float = 0.0
    waypoint_fraction: float = 1.0
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(lr=2.5e-4, epochs=2, minibatches=2, entropy_coef=0.01))
    net: PlannerNetConfig = PlannerNetConfig()

    def __post_init__(self):
        if self.regime not in (*REGIMES, MIXED):
            raise ValueError(f"regime must be one of {', '.join((*REGIMES, MIXED))}, got {self.regime!r}")
        if self.regime == MIXED and (self.episodes_per_scene < 2 or self.val_episodes < 2 * self.val_scenes):
            raise ValueError("the mixed regime needs episodes_per_scene >= 2 and val_episodes >= 2 * val_scenes")
        check_run_config(self)
        self.pointnav()  # checks the waypoint keys
        if self.init_weights and not Path(self.init_weights).is_file():
            raise ValueError(f"init_weights: no file {self.init_weights!r}")

    def pointnav(self):
        from beyond.sim.pointnav import PointNavConfig

        return PointNavConfig(waypoint_lookahead=self.waypoint_lookahead, waypoint_fraction=self.waypoint_fraction)


# ---- observations -------------------------------------------------------------------------------
OBS_KEYS = ("rgb", "depth", "pointgoal", "prev_action")


def obs_spec(config: PlannerTrainConfig) -> dict:
    h, w = config.height, config.width
    return {"rgb": ((h, w, 3), torch.uint8), "depth": ((h, w, 1), torch.float32),
            "pointgoal": ((2,), torch.float32), "prev_action": ((), torch.long)}


def policy_obs(env_obs: dict, prev_action: torch.Tensor) -> dict:
    """The planner's input from a batched PointNav observation: ``prev_action`` is 0 at the start
    of an episode, else the previous action id + 1."""
    return {"rgb": torch.from_numpy(env_obs["rgb"]), "depth": torch.from_numpy(env_obs["depth"]),
            "pointgoal": torch.from_numpy(env_obs["pointgoal_with_gps_compass"]), "prev_action": prev_action}


# ---- evaluation -------------------------------------------------------------------------------------
@torch.no_grad()
def evaluate_planner(model: PlannerNet, dataset, env_config, episodes: int | None = None,
                     deterministic: bool = True, progress: bool = False, pointnav=None) -> dict:
    """Success, SPL, SoftSPL, distance to goal and collisions of the planner on PointNav
    ``dataset`` (its first ``episodes``), one episode at a time, greedy actions by default. The
    frames are the env's (``env_config.sensor``): the network area-averages them to its input;
    ``pointnav``: the task's PointNavConfig (moving goals), habitat's PointNav by default."""
    from beyond.sim.pointnav import PointNavEnv

    env = PointNavEnv(env_config, dataset=dataset, pointnav=pointnav)
    keys = (*EPISODE_METRICS, "num_collisions", "num_steps")
    return mean_episode_metrics(PointNavNetAgent(model.eval(), deterministic), env, episodes, keys, progress,
                                desc="eval planner")


class PointNavNetAgent(Agent):
    """A ``PlannerNet`` acting alone on PointNav observations (its STOP ends the episode): the
    trainer's validation and ``beyond eval-planner``. ``deterministic``: the most likely action,
    else one drawn from a generator seeded with ``seed`` at every reset."""

    def __init__(self, model: PlannerNet, deterministic: bool = True, seed: int = 0):
        self.model, self.deterministic, self.seed = model, deterministic, int(seed)
        self.reset()

    def reset(self) -> None:
        self.hidden, self.mask = self.model.initial_hidden(1), torch.zeros(1)
        self.prev = torch.zeros(1, dtype=torch.long)
        self.generator = torch.Generator().manual_seed(self.seed)

    @torch.no_grad()
    def act(self, observations: dict) -> dict:
        batch = policy_obs({key: v[None] for key, v in observations.items()}, self.prev)
        logits, _, self.hidden = self.model(batch, self.hidden, self.mask)
        if self.deterministic:
            action = int(logits.argmax(1))
        else:
            action = int(torch.multinomial(torch.softmax(logits, 1), 1, generator=self.generator))
        self.prev, self.mask = torch.tensor([action + 1]), torch.ones(1)
        return {"action": action}


# ---- the run ------------------------------------------------------------------------------------------
def train_datasets(config: PlannerTrainConfig):
    """The training episodes (train split) and the selection episodes (val scenes
    ``val_first_scene..``), generated deterministically from the config; in the mixed regime,
    each scene's local episodes then its standard ones."""
    from beyond.sim.pointnav_dataset import concat_pointnav_datasets, generate_pointnav_dataset

    def make(lo_hi, per_scene, val_per_scene):
        lo, hi = lo_hi
        # Eight starts per goal: a reset's geodesic field is searched once per goal (most of its cost).
        train = generate_pointnav_dataset("train", config.train_scenes, episodes_per_scene=per_scene,
                                          min_geodesic=lo, max_geodesic=hi, seed=config.seed, progress=False,
                                          episodes_per_goal=8)
        val = generate_pointnav_dataset("val", config.val_scenes, first_scene=config.val_first_scene,
                                        episodes_per_scene=val_per_scene, min_geodesic=lo, max_geodesic=hi,
                                        seed=config.seed, progress=False)
        return train, val

    per_scene = math.ceil(config.val_episodes / config.val_scenes)
    if config.regime != MIXED:
        return make(REGIMES[config.regime], config.episodes_per_scene, per_scene)
    local = make(LOCAL, config.episodes_per_scene // 2, math.ceil(per_scene / 2))
    standard = make(STANDARD, config.episodes_per_scene - config.episodes_per_scene // 2, per_scene // 2 or 1)
    # The validation takes the first val_episodes: interleave the two so that it sees both.
    return (concat_pointnav_datasets([local[0], standard[0]]),
            concat_pointnav_datasets([local[1], standard[1]], interleave=True))


def oracle_actions(envs) -> torch.Tensor:
    """The greedy oracle's action in every sub-environment (ground truth: DAgger labels only)."""
    from beyond.sim.oracle_rollout import oracle_for

    out = []
    for env in envs.envs:
        task = env.task
        task.distance_to_goal()  # extends a bounded goal field if the agent has gone past its bound
        s = task.agent_state
        out.append(oracle_for(task).act(s.position[0], s.position[2], s.yaw))
    return torch.tensor(out, dtype=torch.long)


def initial_planner(config: PlannerTrainConfig) -> PlannerNet:
    """The run's starting network: fresh (the trainer seeds it), or ``init_weights`` loaded
    strictly, whose architecture must be the config's ``net``."""
    if not config.init_weights:
        return PlannerNet(config.net)
    from beyond.policies.planner_weights import load_planner

    start, _ = load_planner(config.init_weights)
    if start.config != config.net:
        raise ValueError(f"init_weights {config.init_weights}: its network {start.config} is not the "
                         f"config's net {config.net}")
    return start


def planner_task(config: PlannerTrainConfig, datasets=None) -> TrainTask:
    """The local planner's ``TrainTask``: PointNav envs at the training resolution, PlannerNet."""
    from beyond.sim.vector import BatchedPointNavEnv

    train, val = datasets if datasets is not None else train_datasets(config)
    env_cfg = env_config_for(config)
    pointnav = config.pointnav()
    return TrainTask(
        name="planner", config_dict=run_config_dict(config), make_model=lambda: initial_planner(config),
        make_envs=lambda rank, world: BatchedPointNavEnv(config.num_envs, env_cfg,
                                                         dataset=rank_share(train, rank, world), shuffle=True,
                                                         autoreset="same_step", pointnav=pointnav),
        policy_obs=policy_obs, obs_spec=obs_spec(config), hidden_size=config.net.hidden_size,
        evaluate=lambda model: evaluate_planner(model, val, env_cfg, config.val_episodes, pointnav=pointnav),
        save_weights=save_planner, oracle_actions=oracle_actions)


def train_planner(config: PlannerTrainConfig, out: str | Path, device: str = "cpu", progress: bool = True,
                  stop_after: int | None = None, datasets=None) -> dict:
    """``beyond.rl.trainer.train`` of the planner's task (see there for the files of a run)."""
    return train(planner_task(config, datasets), config, out, device, progress, stop_after)
