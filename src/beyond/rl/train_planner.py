"""``beyond train-planner``: the local planner (PointNav on RGB-D) trained with DD-PPO.

One process per rank (``torchrun``, or ``--nproc N`` which launches it); each rank steps its own
batched PointNav envs with its own seeds, collects a rollout, and the PPO update's gradients are
averaged by DistributedDataParallel. A rank stops collecting once ``sync_frac`` of the ranks have
finished their rollout (and it has a quarter of its own). The loop, top to bottom::

    for update in range(start, num_updates):
        collect a rollout (pre-empted if others are done)       # collect_rollout
        bootstrap from the observation after the last step      # storage.compute_returns
        PPO update at the scheduled learning rate               # beyond.rl.ppo.ppo_update
        log; every eval_every updates evaluate on held-out val scenes and keep the best
        (success, then SPL); every checkpoint_every updates write an atomic checkpoint

Exact resume: a checkpoint holds the parameters, the optimiser, every random generator, the
rollout storage's carried-over slot and each env's episode state, so train, kill, resume gives the
parameters of an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from beyond.checkpoint import atomic_torch_save, read_torch_file
from beyond.policies.planner_net import PlannerNet, PlannerNetConfig
from beyond.policies.planner_weights import planner_from_state, save_planner
from beyond.rl.bc import bc_update
from beyond.rl.distributed import Rank, StragglerCounter, all_sum, close_distributed, init_distributed
from beyond.rl.ppo import PPOConfig, ppo_update, scheduled_lr
from beyond.rl.rollout import RolloutStorage

CHECKPOINT_FORMAT = "beyond-planner-train-v1"
REGIMES = {"local": (0.5, 5.0), "standard": (1.0, 30.0)}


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
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(lr=2.5e-4, epochs=2, minibatches=2, entropy_coef=0.01))
    net: PlannerNetConfig = PlannerNetConfig()

    def __post_init__(self):
        if self.regime not in REGIMES:
            raise ValueError(f"regime must be one of {', '.join(REGIMES)}, got {self.regime!r}")
        for name in ("total_frames", "num_envs", "rollout_steps", "train_scenes", "episodes_per_scene", "val_scenes",
                     "val_episodes", "eval_every", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"PlannerTrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.bc_frames <= self.total_frames:
            raise ValueError(f"bc_frames must be in [0, total_frames], got {self.bc_frames}")
        if not 0.0 < self.sync_frac <= 1.0:
            raise ValueError(f"sync_frac must be in (0, 1], got {self.sync_frac}")
        if self.ppo.minibatches > self.num_envs:
            raise ValueError(f"ppo.minibatches ({self.ppo.minibatches}) cannot exceed num_envs ({self.num_envs})")
        if (self.height, self.width) != tuple(self.net.input_size):
            raise ValueError(f"training frames {self.width}x{self.height} must be the network's input size "
                             f"{self.net.input_size[1]}x{self.net.input_size[0]}")


def to_dict(config: PlannerTrainConfig) -> dict:
    d = asdict(config)
    d["net"] = config.net.to_dict()
    return d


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


# ---- the rollout loop -----------------------------------------------------------------------------
@dataclass
class RolloutStats:
    steps: int = 0
    episodes: int = 0
    success: float = 0.0  # sums over the episodes that ended
    spl: float = 0.0
    reward: float = 0.0  # summed episode returns


def oracle_actions(envs) -> torch.Tensor:
    """The greedy oracle's action in every sub-environment (ground truth: labels only)."""
    from beyond.sim.oracle_rollout import oracle_for

    out = []
    for env in envs.envs:
        task = env.task
        task.distance_to_goal()  # extends a bounded goal field if the agent has gone past its bound
        s = task.agent_state
        out.append(oracle_for(task).act(s.position[0], s.position[2], s.yaw))
    return torch.tensor(out, dtype=torch.long)


def collect_rollout(envs, policy: PlannerNet, storage: RolloutStorage, counter: StragglerCounter, update: int,
                    config: PlannerTrainConfig, rank: Rank, generator: torch.Generator,
                    expert_beta: float | None = None) -> RolloutStats:
    """Steps the envs with the policy until the rollout is full, or (DD-PPO pre-emption) until
    ``sync_frac`` of the ranks are done and this one has at least a quarter of its steps. With
    ``expert_beta`` (DAgger), the storage's actions are the oracle's and the envs execute the
    oracle's with that probability, the policy's otherwise."""
    stats = RolloutStats()
    min_steps = max(1, config.rollout_steps // 4)
    need = math.ceil(config.sync_frac * rank.world_size)
    while storage.step < config.rollout_steps:
        if rank.distributed and storage.step >= min_steps and counter.count(update) >= need:
            break
        obs, hidden, masks = storage.last_inputs()
        action, logprob, value, next_hidden = act(policy, obs, hidden, masks, generator)
        if expert_beta is not None:
            label = oracle_actions(envs)
            take = torch.rand(envs.num_envs, generator=generator) < expert_beta
            action, executed = label, torch.where(take, label, action)
        else:
            executed = action
        env_obs, rewards, terms, truncs, info = envs.step(executed.numpy())
        dones = torch.from_numpy(terms | truncs)
        prev = torch.where(dones, torch.zeros_like(executed), executed + 1)
        storage.insert(action, logprob, value, torch.from_numpy(rewards).float(), dones,
                       policy_obs(env_obs, prev), next_hidden)
        stats.steps += envs.num_envs
        if "episode" in info:
            ended = info["_episode"]
            stats.episodes += int(ended.sum())
            stats.success += float(info["episode"]["success"][ended].sum())
            stats.spl += float(info["episode"]["spl"][ended].sum())
            stats.reward += float(info["episode"]["r"][ended].sum())
    counter.done(update)
    return stats


@torch.no_grad()
def act(policy: PlannerNet, obs, hidden, masks, generator: torch.Generator):
    """A sampled action (from ``generator``, so rollouts are reproducible), its log-probability,
    the value and the new hidden state."""
    logits, value, h = policy(obs, hidden, masks)
    probs = torch.softmax(logits, dim=1)
    action = torch.multinomial(probs, 1, generator=generator)[:, 0]
    logprob = torch.log_softmax(logits, dim=1).gather(1, action[:, None])[:, 0]
    return action, logprob, value, h


# ---- evaluation -------------------------------------------------------------------------------------
@torch.no_grad()
def evaluate_planner(model: PlannerNet, dataset, env_config, episodes: int | None = None,
                     deterministic: bool = True, progress: bool = False) -> dict:
    """Success, SPL, SoftSPL, distance to goal and collisions of the planner on PointNav
    ``dataset`` (its first ``episodes``), one episode at a time, greedy actions by default. The
    frames are the env's (``env_config.sensor``): the network area-averages them to its input."""
    from tqdm import tqdm

    from beyond.sim.pointnav import PointNavEnv

    env = PointNavEnv(env_config, dataset=dataset)
    n = len(env.dataset.episodes) if episodes is None else min(episodes, len(env.dataset.episodes))
    keys = ("success", "spl", "softspl", "distance_to_goal", "num_collisions", "num_steps")
    totals = dict.fromkeys(keys, 0.0)
    model.eval()
    for k in tqdm(range(n), desc="eval planner", unit="ep", disable=not progress):
        obs, info = env.reset(options={"episode_index": k})
        hidden, mask = model.initial_hidden(1), torch.zeros(1)
        prev = torch.zeros(1, dtype=torch.long)
        done = False
        while not done:
            batch = policy_obs({key: v[None] for key, v in obs.items()}, prev)
            logits, _, hidden = model(batch, hidden, mask)
            if deterministic:
                action = int(logits.argmax(1))
            else:
                action = int(torch.distributions.Categorical(logits=logits).sample())
            obs, _, term, trunc, info = env.step(action)
            prev, mask = torch.tensor([action + 1]), torch.ones(1)
            done = term or trunc
        for key in keys:
            totals[key] += float(info[key])
    return {key: v / max(n, 1) for key, v in totals.items()} | {"episodes": n}


# ---- checkpoints ------------------------------------------------------------------------------------
def _rng_state(generators: dict) -> dict:
    return {"torch": torch.get_rng_state(), **{k: g.get_state() for k, g in generators.items()}}


def _set_rng_state(state: dict, generators: dict) -> None:
    torch.set_rng_state(state["torch"])
    for k, g in generators.items():
        g.set_state(state[k])


def _rank_state_path(out: Path, rank: int) -> Path:
    return out / f"rank{rank}.pt"


def save_checkpoint(out: Path, rank: Rank, config, update, frames, best, model, optimizer, storage, envs,
                    generators) -> None:
    """Each rank writes its own state (envs, carried-over rollout slot, generators) atomically;
    rank 0 then writes the shared one (parameters, optimiser, counters). The shared file names the
    update, so a set torn by a crash between the writes is detected at resume."""
    own = {"update": update, "envs": envs.get_state(), "rng": _rng_state(generators),
           "slot0": {"obs": {k: v[0].clone() for k, v in storage.obs.items()}, "hidden": storage.hidden[0].clone(),
                     "masks": storage.masks[0].clone()}}
    atomic_torch_save(own, _rank_state_path(out, rank.rank))
    if rank.distributed:
        torch.distributed.barrier()
    if rank.is_main:
        atomic_torch_save({"format": CHECKPOINT_FORMAT, "config": to_dict(config), "update": update, "frames": frames,
                           "best": best, "world_size": rank.world_size, "model": model.state_dict(),
                           "optimizer": optimizer.state_dict()}, out / "checkpoint.pt")
    if rank.distributed:
        torch.distributed.barrier()


def load_checkpoint(out: Path, rank: Rank, config, model, optimizer, storage, envs, generators) -> tuple[int, int, dict]:
    """(update, frames, best) of the run in ``out``, with everything restored; (0, 0, {}) if none."""
    path = out / "checkpoint.pt"
    if not path.exists():
        return 0, 0, {}
    ck = read_torch_file(path, "training checkpoint")
    if ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: format {ck.get('format')!r}, expected {CHECKPOINT_FORMAT!r}")
    if ck["config"] != to_dict(config):
        diff = sorted(k for k in set(ck["config"]) | set(to_dict(config))
                      if ck["config"].get(k) != to_dict(config).get(k))
        raise ValueError(f"{path} is a run with another config (differs in {diff}); use another --out")
    if ck["world_size"] != rank.world_size:
        raise ValueError(f"{path} was trained with {ck['world_size']} ranks, now {rank.world_size}: resume with "
                         f"--nproc {ck['world_size']}")
    state = planner_from_state(config.net.to_dict(), ck["model"], str(path)).state_dict()
    model.load_state_dict(state)
    optimizer.load_state_dict(ck["optimizer"])
    own = read_torch_file(_rank_state_path(out, rank.rank), "rank state")
    if own["update"] != ck["update"]:
        raise ValueError(f"{_rank_state_path(out, rank.rank)} is of update {own['update']}, the checkpoint of "
                         f"{ck['update']} (a crash between the two writes): delete {out} or restore them together")
    envs.set_state(own["envs"])
    _set_rng_state(own["rng"], generators)
    storage.reset(own["slot0"]["obs"], own["slot0"]["hidden"], own["slot0"]["masks"])
    return int(ck["update"]), int(ck["frames"]), dict(ck["best"])


# ---- the run ------------------------------------------------------------------------------------------
class _Evaluator(torch.nn.Module):
    """The PPO update's forward pass as a module, so DistributedDataParallel can wrap it."""

    def __init__(self, net: PlannerNet):
        super().__init__()
        self.net = net

    def forward(self, obs, hidden, masks, actions):
        return self.net.evaluate_actions(obs, hidden, masks, actions)


def train_datasets(config: PlannerTrainConfig):
    """The training episodes (train split) and the selection episodes (val scenes
    ``val_first_scene..``), generated deterministically from the config."""
    from beyond.sim.pointnav_dataset import generate_pointnav_dataset

    lo, hi = REGIMES[config.regime]
    # Eight starts per goal: a reset's geodesic field is searched once per goal (most of its cost).
    train = generate_pointnav_dataset("train", config.train_scenes, episodes_per_scene=config.episodes_per_scene,
                                      min_geodesic=lo, max_geodesic=hi, seed=config.seed, progress=False,
                                      episodes_per_goal=8)
    per_scene = math.ceil(config.val_episodes / config.val_scenes)
    val = generate_pointnav_dataset("val", config.val_scenes, first_scene=config.val_first_scene,
                                    episodes_per_scene=per_scene, min_geodesic=lo, max_geodesic=hi, seed=config.seed,
                                    progress=False)
    return train, val


def env_config_for(config: PlannerTrainConfig):
    from beyond.sim.config import EnvConfig, SensorConfig

    return EnvConfig(sensor=SensorConfig(width=config.width, height=config.height))


def train_planner(config: PlannerTrainConfig, out: str | Path, device: str = "cpu", progress: bool = True,
                  stop_after: int | None = None, datasets=None) -> dict:
    """Trains (or resumes) the run in ``out``: ``checkpoint.pt`` + ``rank<k>.pt`` (resume state),
    ``best.pt`` (planner weights, best validation success then SPL), ``model.pt`` (last), TensorBoard
    scalars in ``tb/`` and ``metrics.jsonl``. ``stop_after``: return after that many updates of
    this call (a checkpoint is written), as a kill would; rerun to resume."""
    from torch.nn.parallel import DistributedDataParallel
    from tqdm import tqdm

    from beyond.sim.vector import BatchedPointNavEnv

    out = Path(out)
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: no CUDA device is available")
    rank = init_distributed(dev)
    if dev.type == "cuda":
        dev = torch.device("cuda", rank.local_rank)
    if rank.distributed:
        torch.set_num_threads(1)  # one core per rank
    try:
        out.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(config.seed)  # the same initial parameters on every rank
        model = PlannerNet(config.net).to(dev)
        evaluator = _Evaluator(model)
        if rank.distributed:
            evaluator = DistributedDataParallel(evaluator, device_ids=[dev.index] if dev.type == "cuda" else None)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.ppo.lr, eps=1e-5)
        generators = {"actions": torch.Generator().manual_seed(config.seed * 7919 + rank.rank),
                      "minibatches": torch.Generator().manual_seed(config.seed * 104729 + rank.rank)}
        train, val = datasets if datasets is not None else train_datasets(config)
        env_cfg = env_config_for(config)
        envs = BatchedPointNavEnv(config.num_envs, env_cfg, dataset=train, shuffle=True, autoreset="same_step")
        first, _ = envs.reset(seed=config.seed * 1000 + rank.rank)
        storage = RolloutStorage(config.rollout_steps, config.num_envs, obs_spec(config), (config.net.hidden_size,),
                                 device="cpu")
        storage.reset(policy_obs(first, torch.zeros(config.num_envs, dtype=torch.long)))
        start, frames, best = load_checkpoint(out, rank, config, model, optimizer, storage, envs, generators)
        counter = StragglerCounter(rank)
        per_update = config.num_envs * config.rollout_steps * rank.world_size
        num_updates = max(1, math.ceil(config.total_frames / per_update))
        bc_updates = math.ceil(config.bc_frames / per_update)
        writer = metrics_file = bar = None
        if rank.is_main:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(out / "tb"))
            metrics_file = open(out / "metrics.jsonl", "a")
            bar = tqdm(total=num_updates, initial=start, desc="train-planner", unit="update", disable=not progress)
        done_here = 0
        for update in range(start, num_updates):
            t0 = time.perf_counter()
            model.eval()
            cloning = update < bc_updates
            beta = 1.0 - update / bc_updates if cloning else None
            ro = collect_rollout(envs, model, storage, counter, update, config, rank, generators["actions"], beta)
            with torch.no_grad():
                _, last_value, _ = model(*storage.last_inputs())
            storage.compute_returns(last_value, config.ppo)
            model.train()
            evaluate = lambda b: evaluator(b["obs"], b["hidden"], b["masks"], b["actions"])  # noqa: E731
            if cloning:
                lr = config.bc_lr
                stats = bc_update(evaluate, model.parameters(), optimizer, storage, config.ppo.epochs,
                                  config.ppo.minibatches, lr, config.ppo.max_grad_norm, config.ppo.value_coef,
                                  generators["minibatches"], update)
            else:
                lr = scheduled_lr(config.ppo, (update - bc_updates) / max(1, num_updates - bc_updates))
                stats = ppo_update(evaluate, model.parameters(), optimizer, storage, config.ppo, lr,
                                   generators["minibatches"], update)
            storage.after_update()
            steps, episodes, success, spl, reward = all_sum(
                [ro.steps, ro.episodes, ro.success, ro.spl, ro.reward], rank, torch.device("cpu"))
            frames += int(steps)
            dt = time.perf_counter() - t0
            record = {"update": update + 1, "frames": frames, "fps": steps / dt, "lr": lr,
                      **{f"loss/{k}": v for k, v in stats.items() if k != "lr"}}
            if episodes:
                record |= {"train/success": success / episodes, "train/spl": spl / episodes,
                           "train/reward": reward / episodes, "train/episodes": episodes}
            last = update + 1 == num_updates
            if rank.is_main and ((update + 1) % config.eval_every == 0 or last):
                ev = evaluate_planner(model, val, env_cfg, config.val_episodes)
                record |= {f"val/{k}": v for k, v in ev.items()}
                if (ev["success"], ev["spl"]) > (best.get("success", -1.0), best.get("spl", -1.0)):
                    best = {"success": ev["success"], "spl": ev["spl"], "update": update + 1, "frames": frames}
                    save_planner(model, out / "best.pt", card={"selection": "val success, then SPL", **best,
                                                               "config": to_dict(config)})
            if rank.is_main:
                for k, v in record.items():
                    if k not in ("update", "frames"):
                        writer.add_scalar(k, v, frames)
                metrics_file.write(json.dumps(record) + "\n")
                metrics_file.flush()
                bar.update(1)
                bar.set_postfix(fps=f"{record['fps']:.0f}", success=f"{record.get('train/success', float('nan')):.2f}",
                                val=f"{best.get('success', float('nan')):.2f}")
            done_here += 1
            stopping = stop_after is not None and done_here >= stop_after
            if (update + 1) % config.checkpoint_every == 0 or last or stopping:
                save_checkpoint(out, rank, config, update + 1, frames, best, model, optimizer, storage, envs,
                                generators)
            if stopping:
                break
        finished = start + done_here >= num_updates
        if rank.is_main:
            save_planner(model, out / "model.pt", card={"frames": frames, "config": to_dict(config)})
            bar.close()
            writer.close()
            metrics_file.close()
        envs.close()
        return {"update": start + done_here, "frames": frames, "finished": finished, "best": best,
                "world_size": rank.world_size}
    finally:
        close_distributed()
