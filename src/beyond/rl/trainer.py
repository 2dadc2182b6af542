"""The DD-PPO training loop shared by the project's learned navigators (SPEC.md section 8).

One process per rank (``torchrun``, or ``--nproc N`` which launches it); each rank steps its own
batched envs with its own seeds, collects a rollout, and the PPO update's gradients are averaged
by DistributedDataParallel. A rank stops collecting once ``sync_frac`` of the ranks have finished
their rollout, the others in a world of 2 (``preemption_threshold``), and it has a quarter of its
own. The loop, top to bottom (``train``)::

    for update from start, until total_frames frames are collected (pre-empted updates collect fewer):
        collect a rollout (pre-empted if others are done)        # collect_rollout
            (a time-limit truncation adds gamma V(final obs) to its reward: bootstrap_truncations)
        bootstrap from the observation after the last step       # storage.compute_returns
        DAgger update while fewer than bc_frames are collected, else PPO at the learning rate
            scheduled by the frames collected
        log; every eval_every updates evaluate on held-out val scenes and keep the best
        (success, then SPL); every checkpoint_every updates write an atomic checkpoint

What differs between the local planner and the end-to-end ObjectNav baseline (the network, the
envs, the observations, the evaluation, the oracle's labels) comes in a ``TrainTask``; the run's
settings in a frozen config with the fields ``train`` reads (``PlannerTrainConfig`` is one).

Exact resume: a checkpoint holds the parameters, the optimiser, every random generator, the
rollout storage's carried-over slot and each env's episode state, so train, kill, resume gives the
parameters of an uninterrupted run.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from beyond.agents.base import run_episode
from beyond.checkpoint import atomic_torch_save, load_state_strict, read_torch_file
from beyond.rl.bc import bc_update
from beyond.rl.gae import bootstrap_truncations
from beyond.rl.distributed import (Rank, StragglerCounter, all_sum, close_distributed, init_distributed,
                                   preemption_threshold)
from beyond.rl.ppo import ppo_update, scheduled_lr
from beyond.rl.rollout import RolloutStorage


@dataclass
class TrainTask:
    """What one kind of training needs besides the loop.

    ``model`` has ``forward(obs, hidden, masks) -> (output, value, hidden)``, ``sample(obs,
    hidden, masks, generator) -> (action, logprob, value, hidden)``, ``initial_hidden`` and
    ``evaluate_actions`` (``beyond.policies.planner_net.PlannerNet``'s interface; the global
    policy's ``GlobalPolicyNet`` has the same with a continuous 2-D action)."""

    name: str  # names the checkpoint format and the progress bar
    config_dict: dict  # the run's config as saved in checkpoints (a resume must match it)
    make_model: Callable[[], torch.nn.Module]
    # (rank, world size) -> a BatchedEnv with same-step autoreset and get/set_state, over the rank's
    # own part of the train episodes (``rank_share``)
    make_envs: Callable[[int, int], object]
    policy_obs: Callable[[dict, torch.Tensor], dict]  # (batched env obs, prev action + 1) -> model input
    obs_spec: dict
    hidden_size: int
    evaluate: Callable[[torch.nn.Module], dict]  # validation metrics with at least success and spl
    save_weights: Callable[[torch.nn.Module, Path, dict], None]
    oracle_actions: Callable[[object], torch.Tensor] | None = None  # DAgger labels (ground truth)
    action_shape: tuple[int, ...] = ()  # () with torch.long: a discrete action; (2,) float32: the global goal
    action_dtype: torch.dtype = torch.long
    # Validate the starting network before the first update and let it compete for best.pt: where
    # the start is already a policy (the global policy's prior), training must beat it to replace it.
    evaluate_initial: bool = False


def run_config_dict(config) -> dict:
    """A run config as the plain dict its checkpoints compare (the network config by its ``to_dict``)."""
    from dataclasses import asdict

    d = asdict(config)
    d["net"] = config.net.to_dict()
    return d


def env_config_for(config):
    """The simulator config of a run: the default sensors at the run's frame size (and the run's
    ``scenes_dir`` for mesh scenes, where it has one)."""
    from beyond.sim.config import EnvConfig, SensorConfig

    return EnvConfig(sensor=SensorConfig(width=config.width, height=config.height),
                     scenes_dir=getattr(config, "scenes_dir", ""))


def objectnav_datasets_for(config):
    """(train, val) ObjectNav episodes of a run with ObjectNav episodes (the global policy, the
    DD-PPO baseline): from its ``train_dataset`` / ``val_dataset`` files when it names them (the
    first ``val_episodes`` of the val file select the checkpoints), else generated from its
    episode fields."""
    from beyond.sim.dataset import ObjectNavDataset
    from beyond.sim.episodes import train_and_val_datasets

    if not config.train_dataset and not config.val_dataset:
        return train_and_val_datasets(config.train_scenes, config.episodes_per_scene, config.val_first_scene,
                                      config.val_scenes, config.val_episodes, config.seed)
    if not (config.train_dataset and config.val_dataset):
        raise ValueError("train.train_dataset and train.val_dataset go together: name both files")
    train_ds, val = ObjectNavDataset.load(config.train_dataset), ObjectNavDataset.load(config.val_dataset)
    if len(val.episodes) < config.val_episodes:
        raise ValueError(f"{config.val_dataset} has {len(val.episodes)} episodes; train.val_episodes is "
                         f"{config.val_episodes}")
    return train_ds, replace(val, episodes=list(val.episodes[:config.val_episodes]))


def rank_share(dataset, rank: int, world_size: int):
    """Rank ``rank``'s own part of a train dataset: whole scenes when there are at least
    ``world_size`` of them (``shard``), so no two ranks train on the same homes."""
    return dataset if world_size == 1 else dataset.shard(rank, world_size)


def check_run_config(config) -> None:
    """The checks every run config needs (the fields ``train`` reads, and the episode counts)."""
    name = type(config).__name__
    for field in ("total_frames", "num_envs", "rollout_steps", "train_scenes", "episodes_per_scene", "val_scenes",
                  "val_episodes", "eval_every", "checkpoint_every"):
        if getattr(config, field) < 1:
            raise ValueError(f"{name}.{field} must be >= 1, got {getattr(config, field)}")
    if not 0 <= config.bc_frames <= config.total_frames:
        raise ValueError(f"bc_frames must be in [0, total_frames], got {config.bc_frames}")
    if not 0.0 < config.sync_frac <= 1.0:
        raise ValueError(f"sync_frac must be in (0, 1], got {config.sync_frac}")
    if config.ppo.minibatches > config.num_envs:
        raise ValueError(f"ppo.minibatches ({config.ppo.minibatches}) cannot exceed num_envs ({config.num_envs})")
    if hasattr(config.net, "input_size") and (config.height, config.width) != tuple(config.net.input_size):
        raise ValueError(f"training frames {config.width}x{config.height} must be the network's input size "
                         f"{config.net.input_size[1]}x{config.net.input_size[0]}")


EPISODE_METRICS = ("success", "spl", "softspl", "distance_to_goal")


def mean_episode_metrics(agent, env, episodes: int | None = None, keys=EPISODE_METRICS, progress: bool = False,
                         desc: str = "eval") -> dict:
    """The means of the info ``keys`` (success, SPL, SoftSPL and distance to goal) of ``agent``
    over the first ``episodes`` (all if None) of an ObjectNav or PointNav ``env``'s dataset, in
    order: the validation of every trainer."""
    from tqdm import tqdm

    n = len(env.dataset.episodes) if episodes is None else min(episodes, len(env.dataset.episodes))
    totals = dict.fromkeys(keys, 0.0)
    for k in tqdm(range(n), desc=desc, unit="ep", disable=not progress):
        info = run_episode(agent, env, k)
        for key in keys:
            totals[key] += float(info[key])
    return {key: v / max(n, 1) for key, v in totals.items()} | {"episodes": n}


# ---- the rollout loop -----------------------------------------------------------------------------
@dataclass
class RolloutStats:
    steps: int = 0
    episodes: int = 0
    success: float = 0.0  # sums over the episodes that ended
    spl: float = 0.0
    reward: float = 0.0  # summed episode returns
    sim_steps: int = 0  # simulator steps, where an env step spans several (the global policy's)


def collect_rollout(task: TrainTask, envs, policy, storage: RolloutStorage, counter: StragglerCounter, update: int,
                    config, rank: Rank, generator: torch.Generator, expert_beta: float | None = None) -> RolloutStats:
    """Steps the envs with the policy until the rollout is full, or (DD-PPO pre-emption) until
    ``preemption_threshold`` ranks are done and this one has at least a quarter of its steps. With
    ``expert_beta`` (DAgger), the storage's actions are the oracle's and the envs execute the
    oracle's with that probability, the policy's otherwise."""
    stats = RolloutStats()
    min_steps = max(1, config.rollout_steps // 4)
    need = preemption_threshold(rank.world_size, config.sync_frac)
    dev = storage.device
    while storage.step < config.rollout_steps:
        if rank.distributed and storage.step >= min_steps and counter.count(update) >= need:
            break
        obs, hidden, masks = storage.last_inputs()
        with torch.no_grad():
            action, logprob, value, next_hidden = policy.sample(obs, hidden, masks, generator)
        executed = action
        if expert_beta is not None:
            label = task.oracle_actions(envs).to(dev)
            take = torch.rand(envs.num_envs, generator=generator, device=generator.device) < expert_beta
            take = take.to(dev).view(-1, *([1] * (action.ndim - 1)))  # per env, for discrete and vector actions
            action, executed = label, torch.where(take, label, action)
        executed = actions_to_host(executed)  # the envs step on the CPU
        env_obs, rewards, terms, truncs, info = envs.step(executed.numpy())
        dones = torch.from_numpy(terms | truncs)
        # the previous action input of discrete policies (0 at an episode's start, else id + 1)
        prev = torch.where(dones, torch.zeros_like(executed), executed + 1) if executed.ndim == 1 else None
        rewards = torch.from_numpy(rewards).float().to(dev)
        # a global decision lasts the simulator steps it spanned: discounted by gamma ** that many
        durations = torch.ones(envs.num_envs)
        if "sim_steps" in info:
            durations = torch.from_numpy(np.maximum(np.asarray(info["sim_steps"], dtype=np.float32), 1.0))
        cut = truncs & ~terms
        if cut.any():  # the time limit, not the task, ended these: bootstrap from their final observation
            rewards = bootstrap_truncations(rewards, torch.from_numpy(terms).to(dev), torch.from_numpy(truncs).to(dev),
                                            _final_values(task, policy, info, cut, executed, next_hidden),
                                            (config.ppo.gamma ** durations).to(dev))
        storage.insert(action, logprob, value, rewards, dones, task.policy_obs(env_obs, prev), next_hidden,
                       durations)
        stats.steps += envs.num_envs
        stats.sim_steps += int(info["sim_steps"].sum()) if "sim_steps" in info else envs.num_envs
        ended = info["_episode"]
        stats.episodes += int(ended.sum())
        stats.success += float(info["episode"]["success"][ended].sum())
        stats.spl += float(info["episode"]["spl"][ended].sum())
        if "look_around_episodes" in info:  # the global policy's: episodes that asked for no decision
            stats.episodes += int(info["look_around_episodes"].sum())
            stats.success += float(info["look_around_success"].sum())
            stats.spl += float(info["look_around_spl"].sum())
        stats.reward += float(info["episode"]["r"][ended].sum())
    counter.done(update)
    return stats


def actions_to_host(actions: torch.Tensor) -> torch.Tensor:
    """The policy's actions as the CPU tensor the envs step with (a copy from the device, if any)."""
    return actions.cpu()


def to_device(obs: dict, device: torch.device) -> dict:
    """A policy input (a dict of tensors) on ``device``."""
    return {k: v.to(device) for k, v in obs.items()}


def _final_values(task: TrainTask, policy, info: dict, cut, executed: torch.Tensor,
                  next_hidden: torch.Tensor) -> torch.Tensor:
    """V(final observation) [N] of the sub-environments ``cut`` (NaN elsewhere), on the policy's
    device, from the state the policy carries out of the step (``next_hidden``, no episode start);
    ``executed``: the step's actions, on the CPU."""
    if "final_obs" not in info:
        raise ValueError("a truncated episode's final observation is missing: the trainers need the batched env's "
                         "autoreset='same_step' (info['final_obs'])")
    dev = next_hidden.device
    idx = torch.from_numpy(np.flatnonzero(cut))
    idx_dev = idx.to(dev)
    finals = [info["final_obs"][int(i)] for i in idx]
    batch = {k: np.stack([np.asarray(f[k]) for f in finals]) for k in finals[0]}
    prev = executed[idx] + 1 if executed.ndim == 1 else None
    with torch.no_grad():
        _, v, _ = policy(to_device(task.policy_obs(batch, prev), dev), next_hidden[idx_dev],
                         torch.ones(len(idx), device=dev))
    out = torch.full((len(cut),), float("nan"), device=dev)
    out[idx_dev] = v.float()
    return out


def drop_metrics_after(path: Path, update: int) -> None:
    """Keeps the lines of ``metrics.jsonl`` up to ``update`` (the checkpoint a run resumes from):
    the updates after it are done again and logged again."""
    if not path.is_file():
        return
    kept = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["update"] <= update]
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(line + "\n" for line in kept))
    tmp.replace(path)


# ---- checkpoints ------------------------------------------------------------------------------------
def _rng_state(generators: dict) -> dict:
    return {"torch": torch.get_rng_state(), **{k: g.get_state() for k, g in generators.items()}}


def _set_rng_state(state: dict, generators: dict) -> None:
    torch.set_rng_state(state["torch"])
    for k, g in generators.items():
        g.set_state(state[k])


def _rank_state_path(out: Path, rank: int) -> Path:
    return out / f"rank{rank}.pt"


def save_checkpoint(out: Path, task: TrainTask, rank: Rank, update, frames, best, model, optimizer, storage, envs,
                    generators, sim_steps: int | None = None) -> None:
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
        atomic_torch_save({"format": f"beyond-{task.name}-train-v1", "config": task.config_dict, "update": update,
                           "frames": frames, "sim_steps": frames if sim_steps is None else sim_steps,
                           "best": best, "world_size": rank.world_size,
                           "model": model.state_dict(), "optimizer": optimizer.state_dict()}, out / "checkpoint.pt")
    if rank.distributed:
        torch.distributed.barrier()


def load_checkpoint(out: Path, task: TrainTask, rank: Rank, model, optimizer, storage, envs,
                    generators) -> tuple[int, int, dict, int]:
    """(update, frames, best, sim_steps) of the run in ``out``, with everything restored;
    (0, 0, {}, 0) if none."""
    path = out / "checkpoint.pt"
    if not path.exists():
        return 0, 0, {}, 0
    ck = read_torch_file(path, "training checkpoint")
    fmt = f"beyond-{task.name}-train-v1"
    if ck.get("format") != fmt:
        raise ValueError(f"{path}: format {ck.get('format')!r}, expected {fmt!r}")
    mine = task.config_dict
    if ck["config"] != mine:
        diff = sorted(k for k in set(ck["config"]) | set(mine) if ck["config"].get(k) != mine.get(k))
        raise ValueError(f"{path} is a run with another config (differs in {diff}); use another --out")
    if ck["world_size"] != rank.world_size:
        raise ValueError(f"{path} was trained with {ck['world_size']} ranks, now {rank.world_size}: resume with "
                         f"--nproc {ck['world_size']}")
    load_state_strict(model, ck["model"], str(path))
    optimizer.load_state_dict(ck["optimizer"])
    own = read_torch_file(_rank_state_path(out, rank.rank), "rank state")
    if own["update"] != ck["update"]:
        raise ValueError(f"{_rank_state_path(out, rank.rank)} is of update {own['update']}, the checkpoint of "
                         f"{ck['update']} (a crash between the two writes): delete {out} or restore them together")
    envs.set_state(own["envs"])
    _set_rng_state(own["rng"], generators)
    storage.reset(own["slot0"]["obs"], own["slot0"]["hidden"], own["slot0"]["masks"])
    return int(ck["update"]), int(ck["frames"]), dict(ck["best"]), int(ck.get("sim_steps", ck["frames"]))


# ---- the run ------------------------------------------------------------------------------------------
def keep_if_best(task: TrainTask, model, out: Path, ev: dict, best: dict, update: int, frames: int) -> dict:
    """The run's best after validation ``ev`` at ``update``: if ``ev`` beats ``best`` by success,
    then SPL (SPEC.md 6.9), then SoftSPL (the tie-break while no episode succeeds), ``model`` is
    written to ``best.pt`` and the new record returned; else ``best`` unchanged."""
    key = (ev["success"], ev["spl"], ev.get("softspl", 0.0))
    if key <= (best.get("success", -1.0), best.get("spl", -1.0), best.get("softspl", -1.0)):
        return best
    best = {"success": ev["success"], "spl": ev["spl"], "softspl": ev.get("softspl", 0.0), "update": update,
            "frames": frames}
    task.save_weights(model, out / "best.pt", {"selection": "val success, then SPL, then SoftSPL", **best,
                                               "config": task.config_dict})
    return best


def training_device(device: str | torch.device) -> torch.device:
    """``--device`` of the RL trainers: cpu, cuda or cuda:K (an error names what is missing)."""
    try:
        dev = torch.device(device)
    except RuntimeError as e:
        raise ValueError(f"--device {device!r} is not a device name (cpu, cuda, cuda:0, ...)") from e
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"--device {device}: the RL trainers run on cpu or cuda")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {device}: no CUDA device is available on this machine; use --device cpu")
    return dev


def cpu_copy(model: torch.nn.Module) -> torch.nn.Module:
    """``model`` itself if it is on the CPU, else a CPU copy: validation runs the agents, and
    saves weights, on the CPU whatever device trains."""
    first = next(model.parameters(), None)
    if first is None or first.device.type == "cpu":
        return model
    import copy

    return copy.deepcopy(model).to("cpu")


class _Evaluator(torch.nn.Module):
    """The PPO update's forward pass as a module, so DistributedDataParallel can wrap it."""

    def __init__(self, net: torch.nn.Module):
        super().__init__()
        self.net = net

    def forward(self, obs, hidden, masks, actions):
        return self.net.evaluate_actions(obs, hidden, masks, actions)


def train(task: TrainTask, config, out: str | Path, device: str = "cpu", progress: bool = True,
          stop_after: int | None = None) -> dict:
    """Trains (or resumes) the run in ``out``: ``checkpoint.pt`` + ``rank<k>.pt`` (resume state),
    ``best.pt`` (weights, best validation success then SPL), ``model.pt`` (last), TensorBoard
    scalars in ``tb/`` and ``metrics.jsonl``. ``stop_after``: return after that many updates of
    this call (a checkpoint is written), as a kill would; rerun to resume."""
    from torch.nn.parallel import DistributedDataParallel
    from tqdm import tqdm

    out = Path(out)
    if config.bc_frames > 0 and task.oracle_actions is None:
        raise ValueError(f"bc_frames={config.bc_frames}: the {task.name} task has no teacher for behaviour cloning")
    dev = training_device(device)
    rank = init_distributed(dev)
    if dev.type == "cuda" and dev.index is None:  # one GPU per rank of the node
        dev = torch.device("cuda", rank.local_rank % torch.cuda.device_count())
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    if rank.distributed:
        torch.set_num_threads(1)  # one core per rank
    try:
        out.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(config.seed)  # the same initial parameters on every rank
        model = task.make_model().to(dev)
        evaluator = _Evaluator(model)
        if rank.distributed:
            evaluator = DistributedDataParallel(evaluator, device_ids=[dev.index] if dev.type == "cuda" else None)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.ppo.lr, eps=1e-5)
        # The actions are drawn on the policy's device; the minibatches are shuffled on the CPU.
        generators = {"actions": torch.Generator(device=dev).manual_seed(config.seed * 7919 + rank.rank),
                      "minibatches": torch.Generator().manual_seed(config.seed * 104729 + rank.rank)}
        envs = task.make_envs(rank.rank, rank.world_size)
        first, _ = envs.reset(seed=config.seed * 1000 + rank.rank)
        storage = RolloutStorage(config.rollout_steps, config.num_envs, task.obs_spec, (task.hidden_size,),
                                 task.action_shape, task.action_dtype, device=dev)
        storage.reset(task.policy_obs(first, torch.zeros(config.num_envs, dtype=torch.long)))
        start, frames, best, total_sim_steps = load_checkpoint(out, task, rank, model, optimizer, storage, envs,
                                                               generators)
        counter = StragglerCounter(rank)
        per_update = config.num_envs * config.rollout_steps * rank.world_size
        num_updates = max(1, math.ceil(config.total_frames / per_update))  # without pre-emption
        writer = metrics_file = bar = None
        if rank.is_main:
            from torch.utils.tensorboard import SummaryWriter

            writer = SummaryWriter(str(out / "tb"))
            drop_metrics_after(out / "metrics.jsonl", start)  # a restart redoes the updates past its checkpoint
            metrics_file = open(out / "metrics.jsonl", "a")
            bar = tqdm(total=num_updates, initial=start, desc=f"train-{task.name}", unit="update",
                       disable=not progress)
        best_at_start = dict(best)  # the same on every rank (the checkpoint's)
        if rank.is_main and task.evaluate_initial and start == 0 and not best:
            on_cpu = cpu_copy(model)
            ev = task.evaluate(on_cpu)
            best = keep_if_best(task, on_cpu, out, ev, best, 0, 0)
            metrics_file.write(json.dumps({"update": 0, "frames": 0, "sim_steps": 0,
                                          **{f"val/{k}": v for k, v in ev.items()}}) + "\n")
            metrics_file.flush()
        if rank.distributed and task.evaluate_initial and start == 0 and not best_at_start:
            if rank.is_main:
                counter.signal("validated_0")
            else:
                counter.wait_for("validated_0")
        done_here, update = 0, start
        # Until total_frames are collected: a pre-empted update collects fewer than per_update, so
        # the count, not the nominal number of updates, ends the run (and schedules BC and the lr).
        while frames < config.total_frames:
            t0 = time.perf_counter()
            model.eval()
            cloning = frames < config.bc_frames
            beta = 1.0 - frames / config.bc_frames if cloning else None
            ro = collect_rollout(task, envs, model, storage, counter, update, config, rank, generators["actions"], beta)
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
                lr = scheduled_lr(config.ppo, (frames - config.bc_frames) / max(1, config.total_frames
                                                                                 - config.bc_frames))
                stats = ppo_update(evaluate, model.parameters(), optimizer, storage, config.ppo, lr,
                                   generators["minibatches"], update)
            storage.after_update()
            steps, episodes, success, spl, reward, sim_steps = all_sum(
                [ro.steps, ro.episodes, ro.success, ro.spl, ro.reward, ro.sim_steps], rank, dev)
            frames += int(steps)
            total_sim_steps += int(sim_steps)
            dt = time.perf_counter() - t0
            record = {"update": update + 1, "frames": frames, "fps": steps / dt, "lr": lr,
                      **{f"loss/{k}": v for k, v in stats.items() if k != "lr"}}
            if sim_steps != steps or total_sim_steps != frames:  # an env step spans several
                record |= {"sim_steps": total_sim_steps, "sim_steps_per_s": sim_steps / dt}
            if episodes:
                record |= {"train/success": success / episodes, "train/spl": spl / episodes,
                           "train/reward": reward / episodes, "train/episodes": episodes}
            last = frames >= config.total_frames
            validating = (update + 1) % config.eval_every == 0 or last
            if rank.is_main and validating:
                on_cpu = cpu_copy(model)
                ev = task.evaluate(on_cpu)
                record |= {f"val/{k}": v for k, v in ev.items()}
                best = keep_if_best(task, on_cpu, out, ev, best, update + 1, frames)
            if rank.distributed and validating:
                # The other ranks wait through the store: a validation may take longer than the
                # collectives' timeout, and waiting in the next all-reduce would end the run.
                if rank.is_main:
                    counter.signal(f"validated_{update + 1}")
                else:
                    counter.wait_for(f"validated_{update + 1}")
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
                save_checkpoint(out, task, rank, update + 1, frames, best, model, optimizer, storage, envs, generators,
                                total_sim_steps)
            update += 1
            if stopping:
                break
        finished = frames >= config.total_frames
        if rank.is_main:
            task.save_weights(cpu_copy(model), out / "model.pt", {"frames": frames, "config": task.config_dict})
            bar.close()
            writer.close()
            metrics_file.close()
        envs.close()
        return {"update": update, "frames": frames, "sim_steps": total_sim_steps,
                "finished": finished, "best": best,
                "world_size": rank.world_size}
    finally:
        close_distributed()
