"""Supervised training of the global policy's spatial head on ground-truth goal distances.

The untrained network already points at the nearest frontier by path (its built-in prior), and
PPO on the paper's reward does not move it measurably off that rule: the reward's progress term
pays what the prior already does, and its success term is too rare and too late to say which
frontier would have been better. This module gives the head the signal directly, PONI-style: at
every decision of rollouts on train scenes it records the policy's input and, from the simulator
(ground truth, never an input), the geodesic distance from every pooled cell to the nearest goal
view point. The head's logits over the 64 x 64 cells are then fitted by cross-entropy to

    q(cell) ~ exp(-(G(cell) - min G) / tau)   over the reachable frontier cells,

G the ground-truth distance to the goal: the choice of the oracle-informed selector
(``beyond.agents.frontier_oracle``, the headroom row of the card), softened over frontiers that
are nearly as good. What the map shows (the rooms' objects, their shapes) is all the network has
to predict it from. Behaviour cloning of that choice through the Gaussian (``train.teacher=oracle``)
cannot teach it: its gradient reaches only the 5 x 5 cells around the current largest logit
(``local_soft_argmax``), never a far frontier. Rounds of DAgger: round 0 rolls out the untrained
prior, round r the network of round r - 1; every round's data are kept and refitted.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from beyond.policies.global_policy import FRONTIER_CHANNEL, PATH_CHANNEL, GlobalPolicyConfig, GlobalPolicyNet

__all__ = ["HeadTrainConfig", "reachable_frontier", "frontier_goal_targets", "spatial_head_loss",
           "collect_episodes", "fit_spatial_head", "train_goal_head"]

NO_PATH = 255  # the path plane's value where no path leads (policy_input)


@dataclass(frozen=True)
class HeadTrainConfig:
    """A run of ``beyond train-policy-head`` (saved beside its weights)."""

    SECTION = "train"

    decoding: str = "cartesian"
    train_scenes: int = 60
    episodes_per_scene: int = 4
    first_train_scene: int = 0  # train scenes first_train_scene .. first_train_scene + train_scenes - 1
    rounds: int = 2  # DAgger rounds (round 0: the untrained prior's rollouts)
    epochs: int = 6  # passes over all data kept so far, per round
    lr: float = 3e-4
    tau: float = 0.5  # metres: how much worse than the best frontier still gets weight
    ce_scale: float = 4.0  # inverse temperature of the training softmax over the head's inner logits
    episodes_per_batch: int = 2
    max_grad_norm: float = 1.0
    val_scenes: int = 10  # selection: the agent on val scenes 0..val_scenes-1 (tuning scenes)
    val_episodes: int = 30
    width: int = 160
    height: int = 120
    workers: int = 2
    # the rollouts' segmentation: "gt", or "learned" (the shipped network and the learned agents'
    # map settings: the maps the deployed agent makes, labelling mistakes included)
    perception: str = "gt"
    init: str = ""  # weights to start from (e.g. an earlier run's best.pt); empty: the untrained prior
    seed: int = 0
    net: GlobalPolicyConfig = field(default_factory=lambda: GlobalPolicyConfig(head="spatial"))

    def __post_init__(self):
        if self.net.decoding != self.decoding:
            object.__setattr__(self, "net", replace(self.net, decoding=self.decoding))
        for name in ("train_scenes", "episodes_per_scene", "rounds", "epochs", "episodes_per_batch", "val_scenes",
                     "val_episodes", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"HeadTrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if isinstance(self.first_train_scene, bool) or not isinstance(self.first_train_scene, int) \
                or self.first_train_scene < 0:
            raise ValueError(f"HeadTrainConfig.first_train_scene must be an integer >= 0, "
                             f"got {self.first_train_scene!r}")
        for name in ("lr", "tau", "ce_scale", "max_grad_norm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"HeadTrainConfig.{name} must be a finite number > 0, got {v!r}")
        if self.perception not in ("gt", "learned"):
            raise ValueError(f"HeadTrainConfig.perception must be 'gt' or 'learned', got {self.perception!r}")
        if self.net.head != "spatial":
            raise ValueError("the goal head trains the spatial head: net.head must be 'spatial'")


# ---- the targets and the loss (pure) ---------------------------------------------------------------
def reachable_frontier(distance: np.ndarray, frontier: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The cells a target may weigh: on the frontier, with a path from the agent and a finite
    ground-truth goal distance."""
    return (np.asarray(frontier) > 0) & (np.asarray(path) < NO_PATH) & np.isfinite(distance)


def frontier_goal_targets(distance: np.ndarray, frontier: np.ndarray, path: np.ndarray,
                          tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(q (T, h, w) float32, valid (T,) bool) from ground-truth goal distances ``distance`` (T, h, w)
    and the input's frontier and path planes: q over the frontier cells with a path and a finite
    distance, ``exp(-(G - min G) / tau)`` normalised; ``valid`` False (q all zero) where no such
    cell exists."""
    d = np.asarray(distance, dtype=np.float64)
    ok = reachable_frontier(d, frontier, path)
    d = np.where(ok, d, np.inf)
    best = d.reshape(len(d), -1).min(axis=1)
    valid = np.isfinite(best)
    w = np.where(ok, np.exp(-(d - np.where(valid, best, 0.0)[:, None, None]) / tau), 0.0)
    total = w.reshape(len(w), -1).sum(axis=1)
    q = w / np.where(total > 0, total, 1.0)[:, None, None]
    return q.astype(np.float32), valid


def spatial_head_loss(logits: torch.Tensor, q: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean over the valid steps of the cross-entropy of softmax(``logits``) (T, h, w), over all
    cells, to the target distributions ``q`` (T, h, w); 0 when no step is valid."""
    logp = torch.log_softmax(logits.reshape(len(logits), -1), dim=1)
    ce = -(q.reshape(len(q), -1) * logp).sum(dim=1)
    n = valid.sum()
    return (ce * valid).sum() / n.clamp(min=1)


def head_logits(model: GlobalPolicyNet, episode: dict, ce_scale: float) -> torch.Tensor:
    """The spatial head's inner logits (without its fixed inverse temperature) times ``ce_scale``
    over one recorded episode's decisions (T, h, w), the GRU run over them from a zero state."""
    obs = {"map": episode["map"], "objectgoal": episode["objectgoal"], "compass": episode["compass"]}
    feats, spatial = model._features(obs)
    masks = torch.ones(len(feats), 1)
    masks[0] = 0.0
    out, _ = model._recur(feats, model.initial_hidden(1), masks)
    return model.spatial_logits_map(out, spatial) * (ce_scale / model.config.spatial_scale)


# ---- rollouts -----------------------------------------------------------------------------------
def _policy_train_config(config: HeadTrainConfig):
    from beyond.rl.train_policy import PolicyTrainConfig

    return PolicyTrainConfig(decoding=config.decoding, width=config.width, height=config.height,
                             train_scenes=config.train_scenes, episodes_per_scene=config.episodes_per_scene,
                             val_scenes=config.val_scenes, val_episodes=config.val_episodes, seed=config.seed,
                             net=config.net)


def collect_episodes(config: HeadTrainConfig, dataset, state_dict: dict, seed: int) -> list[dict]:
    """Every episode of ``dataset`` rolled out in ``GlobalPolicyEnv`` by the network with
    ``state_dict`` (Gaussian samples, from ``seed``): per episode, its decisions' inputs (``map``
    uint8, ``objectgoal``, ``compass``), ground-truth ``distance`` planes (float16) and its
    ``success`` / ``spl``; ``{"look_around": True}`` for an episode that ended before its first
    decision (the target handed over in the initial look around)."""
    from beyond.rl.train_policy import make_env

    torch.set_num_threads(1)
    model = GlobalPolicyNet(config.net)
    model.load_state_dict(state_dict)
    model.eval()
    env = make_env(_policy_train_config(config), dataset, shuffle=False, perception=config.perception)
    gen = torch.Generator().manual_seed(seed)
    episodes = []
    for k in range(len(dataset.episodes)):
        try:
            obs, _ = env.reset(options={"episode_index": k})
        except ValueError as e:  # it ended in the look around: no decision to learn from
            if "before its first decision" not in str(e):
                raise
            episodes.append({"look_around": True})
            continue
        hidden, mask = model.initial_hidden(1), torch.zeros(1)
        rec = {"map": [], "objectgoal": [], "compass": [], "distance": []}
        while True:
            rec["map"].append(obs["map"])
            rec["objectgoal"].append(int(np.asarray(obs["objectgoal"]).reshape(-1)[0]))
            rec["compass"].append(float(np.asarray(obs["compass"]).reshape(-1)[0]))
            rec["distance"].append(env.goal_distance_plane().astype(np.float16))
            inp = {"map": torch.from_numpy(obs["map"][None]), "objectgoal": torch.tensor([rec["objectgoal"][-1]]),
                   "compass": torch.tensor([rec["compass"][-1]])}
            u, _, _, hidden = model.sample(inp, hidden, mask, generator=gen)
            mask = torch.ones(1)
            obs, _, term, trunc, info = env.step(u[0].numpy())
            if term or trunc:
                break
        episodes.append({"map": np.stack(rec["map"]), "objectgoal": np.array(rec["objectgoal"], np.int64),
                         "compass": np.array(rec["compass"], np.float32), "distance": np.stack(rec["distance"]),
                         "success": float(info["success"]), "spl": float(info["spl"])})
    return episodes


def head_datasets(config: HeadTrainConfig):
    """(train, selection val) episodes of a run: ``episodes_per_scene`` in each of train scenes
    ``first_train_scene`` onwards, and the trainers' selection episodes on val scenes from 0."""
    from beyond.sim.episodes import train_and_val_datasets

    return train_and_val_datasets(config.train_scenes, config.episodes_per_scene, 0, config.val_scenes,
                                  config.val_episodes, config.seed, train_first_scene=config.first_train_scene)


def _collect_job(args):
    return collect_episodes(*args)


def collect_parallel(config: HeadTrainConfig, dataset, state_dict: dict, seed: int, progress: bool) -> list[dict]:
    """``collect_episodes`` over ``config.workers`` processes, by whole scenes, in dataset order."""
    from tqdm import tqdm

    n = min(config.workers, len(dataset.scene_ids()))
    shards = [dataset.shard(i, n) for i in range(n)]
    # one job a scene in each shard, so that the bar moves
    jobs = []
    for i, shard in enumerate(shards):
        for j, sid in enumerate(shard.scene_ids()):
            part = replace(shard, episodes=[e for e in shard.episodes if e.scene_id == sid])
            jobs.append((config, part, state_dict, seed + 1000 * i + j))
    if n == 1:
        return [e for job in tqdm(jobs, desc="rollouts", unit="scene", disable=not progress)
                for e in _collect_job(job)]
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(n) as pool:
        out = []
        for eps in tqdm(pool.imap(_collect_job, jobs), total=len(jobs), desc="rollouts", unit="scene",
                        disable=not progress):
            out.extend(eps)
    return out


# ---- fitting ------------------------------------------------------------------------------------
def _tensors(episode: dict, tau: float) -> dict:
    q, valid = frontier_goal_targets(episode["distance"].astype(np.float32), episode["map"][:, FRONTIER_CHANNEL],
                                     episode["map"][:, PATH_CHANNEL], tau)
    return {"map": torch.from_numpy(episode["map"]), "objectgoal": torch.from_numpy(episode["objectgoal"]),
            "compass": torch.from_numpy(episode["compass"]), "q": torch.from_numpy(q),
            "valid": torch.from_numpy(valid.astype(np.float32))}


def head_metrics(model: GlobalPolicyNet, episodes: list[dict], config: HeadTrainConfig) -> dict:
    """Loss and the choice's quality over recorded episodes: ``regret_m`` is the mean over the
    valid steps of G near the head's largest logit (the smallest finite G within the soft-argmax
    window around it; the worst frontier's G where none is finite) minus the best frontier's G,
    ``best_rate`` the share of steps with a regret of at most 0.5 m."""
    from beyond.policies.global_policy import SPATIAL_WINDOW

    loss_sum, steps, regret, best = 0.0, 0, 0.0, 0
    w = SPATIAL_WINDOW
    with torch.no_grad():
        for ep in episodes:
            t = _tensors(ep, config.tau)
            v = (t["valid"] > 0).numpy()
            if not v.any():
                continue
            logits = head_logits(model, t, config.ce_scale)
            loss_sum += float(spatial_head_loss(logits, t["q"], t["valid"])) * int(v.sum())
            steps += int(v.sum())
            d = ep["distance"].astype(np.float32)
            ok = reachable_frontier(d, ep["map"][:, FRONTIER_CHANNEL], ep["map"][:, PATH_CHANNEL])
            side = d.shape[-1]
            pick = logits.reshape(len(logits), -1).argmax(1).numpy()
            for i in np.nonzero(v)[0]:
                lo, hi = d[i][ok[i]].min(), d[i][ok[i]].max()
                r, c = divmod(int(pick[i]), side)
                near = d[i, max(r - w, 0):r + w + 1, max(c - w, 0):c + w + 1]
                got = near.min() if np.isfinite(near).any() else hi
                regret += float(got - lo)
                best += int(got - lo <= 0.5)
    return {"loss": loss_sum / max(steps, 1), "regret_m": regret / max(steps, 1), "best_rate": best / max(steps, 1),
            "steps": steps}


def fit_spatial_head(model: GlobalPolicyNet, episodes: list[dict], config: HeadTrainConfig,
                     optimizer: torch.optim.Optimizer, generator: torch.Generator, progress: bool = False) -> float:
    """``config.epochs`` passes of ``spatial_head_loss`` over ``episodes`` (whole episodes through
    the GRU, ``episodes_per_batch`` a step, in a shuffled order); the last epoch's mean loss."""
    from tqdm import tqdm

    model.train()
    data = [_tensors(ep, config.tau) for ep in episodes]
    data = [d for d in data if d["valid"].sum() > 0]
    mean = float("nan")
    for _ in tqdm(range(config.epochs), desc="fit", unit="epoch", disable=not progress):
        order = torch.randperm(len(data), generator=generator).tolist()
        total, count = 0.0, 0
        for b in range(0, len(order), config.episodes_per_batch):
            batch = [data[i] for i in order[b:b + config.episodes_per_batch]]
            losses = [spatial_head_loss(head_logits(model, d, config.ce_scale), d["q"], d["valid"]) for d in batch]
            loss = torch.stack(losses).mean()
            if not torch.isfinite(loss):
                raise FloatingPointError("goal head: non-finite loss")
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.max_grad_norm)
            optimizer.step()
            total, count = total + float(loss.detach()) * len(batch), count + len(batch)
        mean = total / max(count, 1)
    model.eval()
    return mean


# ---- the run ----------------------------------------------------------------------------------
def train_goal_head(config: HeadTrainConfig, out: str | Path, progress: bool = True) -> dict:
    """Rounds of DAgger (collect on train scenes, refit on everything so far), each round's
    network validated in the agent on val scenes 0..val_scenes-1 (ground truth, the training
    frames; ``evaluate_policy``); writes ``round<r>.pt`` every round, ``best.pt`` (by success,
    then SPL; the starting network, ``init`` or the untrained prior, is round -1) and ``metrics.jsonl``."""
    from beyond.policies.global_policy_weights import load_global_policy, save_global_policy, untrained_global_policy
    from beyond.rl.train_policy import evaluate_policy

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pcfg = _policy_train_config(config)
    train_ds, val = head_datasets(config)
    if config.init:
        model, _ = load_global_policy(config.init, config.decoding)
    else:
        model = untrained_global_policy(config.decoding, config.seed)
    if model.config != config.net:
        raise ValueError(f"train.net {config.net} is not the shipped architecture {model.config}")
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    gen = torch.Generator().manual_seed(config.seed)
    log = (out / "metrics.jsonl").open("w")
    card = {"command": "beyond train-policy-head", "config": asdict(config)}

    def record(row):
        print(json.dumps(row, default=float), file=log, flush=True)
        if progress:
            print(json.dumps(row, default=float))

    t0 = time.time()
    val_metrics = evaluate_policy(model, val, pcfg, config.val_episodes)
    best = (val_metrics["success"], val_metrics["spl"], -1)
    record({"round": -1, "val": val_metrics, "minutes": (time.time() - t0) / 60})
    save_global_policy(model, out / "best.pt", {**card, "round": -1, "val": val_metrics})
    data: list[dict] = []
    for r in range(config.rounds):
        rolled = collect_parallel(config, train_ds, model.state_dict(), config.seed + 7919 * r, progress)
        new = [e for e in rolled if "map" in e]
        before = head_metrics(model, new, config)
        data.extend(new)
        loss = fit_spatial_head(model, data, config, optimizer, gen, progress)
        val_metrics = evaluate_policy(model, val, pcfg, config.val_episodes)
        row = {"round": r, "episodes": len(data), "look_around_episodes": len(rolled) - len(new),
               "decisions": int(sum(len(e["map"]) for e in data)),
               "rollout_success": float(np.mean([e["success"] for e in new])),
               "rollout_spl": float(np.mean([e["spl"] for e in new])),
               "new_data_before_fit": before, "fit_loss": loss, "val": val_metrics,
               "minutes": (time.time() - t0) / 60}
        record(row)
        save_global_policy(model, out / f"round{r}.pt", {**card, **row})
        if (val_metrics["success"], val_metrics["spl"]) > best[:2]:
            best = (val_metrics["success"], val_metrics["spl"], r)
            save_global_policy(model, out / "best.pt", {**card, **row})
    log.close()
    return {"best_round": best[2], "best_val_success": best[0], "best_val_spl": best[1],
            "minutes": (time.time() - t0) / 60}
