"""Can what the map shows around a frontier tell which frontier leads to the goal? An offline probe
of the global policy's learnable signal (docs/models/beyond_policy.md, "What the map predicts").

Rolls the untrained prior (nearest frontier by path) out on train scenes with ground-truth labels
(``beyond.rl.goal_head.collect_parallel``: at every decision the policy's input planes and the
ground-truth geodesic distance G from every cell to the goal), caches the rollouts in ROLLOUTS,
then fits linear scores over the reachable frontier cells of each decision, added to the prior's
logits (the deployed head's units), by cross-entropy to ``q ~ exp(-(cost - min cost) / 0.5 m)``:

- features: the share of the 9 x 9 and 25 x 25 pooled cells (1.8 m, 5 m) around the cell held by
  each of the 21 categories, by unseen space, by obstacles and by frontier (48 numbers);
- ``per_target``: one weight vector per target category; ``geometry``: the 6 unseen / obstacle /
  frontier weights shared by all targets;
- cost ``total`` (the path to the frontier + G from it, metres) or ``goal`` (G alone, the
  oracle-informed selector's choice).

Scores are measured on the decisions of the fitting scenes and of held-out train scenes (the last
quarter): ``regret_total`` the mean of (path + G) of the chosen frontier minus the best one's,
``regret_goal`` the same in G, ``best_rate`` the share of decisions within 0.5 m of the best G.
``--policy-out FILE`` (with one ``--model``) writes the prior with the fitted score as its context
term (``GlobalPolicyConfig.context_windows``), for ``--set agent.global_policy.weights=FILE``.

    python scripts/frontier_context_probe.py --rollouts runs/probe/rollouts.pkl --train-scenes 160 \\
        --out runs/probe/results.json
    python scripts/frontier_context_probe.py --rollouts runs/probe/rollouts.pkl --out runs/probe/c2.json \\
        --model per_target_total_l2_0.01 --policy-out runs/probe/context_policy.pt
"""

import argparse
import json
import pickle
import time
from pathlib import Path

import numpy as np
import torch

from beyond.mapping.semantic_map import MapConfig
from beyond.policies.global_policy import (FRONTIER_CHANNEL, PATH_CHANNEL, UNREACHABLE, GlobalPolicyConfig,
                                           context_planes)
from beyond.sim.categories import NUM_CATEGORIES

WINDOWS = (9, 25)  # pooled cells of 0.2 m
# name: (cost, weights shared by all targets on the geometry features only, L2)
MODELS = {"per_target_total_l2_0.0001": ("total", False, 1e-4), "per_target_total_l2_0.01": ("total", False, 1e-2),
          "per_target_goal_l2_0.0001": ("goal", False, 1e-4), "geometry_total_l2_0.0001": ("total", True, 1e-4)}
MAX_CELLS = 512  # frontier cells kept per decision (a random subset beyond that)
HEAD = GlobalPolicyConfig(head="spatial")  # the deployed head's geometry and priors
CELL_M = MapConfig().resolution * HEAD.pool  # metres per pooled cell
# the deployed head's logit per pooled cell of path (its path plane is read in half input sides)
PRIOR_SCALE = HEAD.spatial_scale * HEAD.radius_prior / (HEAD.input_side / 2)


def decision_table(episodes: list, rng: np.random.Generator) -> dict:
    """Every decision with a reachable frontier cell of finite G, padded to MAX_CELLS cells."""
    rows = {k: [] for k in ("x", "path", "goal", "mask", "target")}
    for ep in episodes:
        if "map" not in ep:
            continue
        maps, dist = ep["map"], ep["distance"].astype(np.float32)
        for b in range(0, len(maps), 64):
            feats = context_planes(torch.from_numpy(maps[b:b + 64]).float(), WINDOWS).numpy().astype(np.float16)
            for i in range(len(feats)):
                t = b + i
                ok = (maps[t, FRONTIER_CHANNEL] > 0) & (maps[t, PATH_CHANNEL] < UNREACHABLE) & np.isfinite(dist[t])
                idx = np.flatnonzero(ok.reshape(-1))
                if len(idx) > MAX_CELLS:
                    idx = np.sort(rng.choice(idx, MAX_CELLS, replace=False))
                if not len(idx):
                    continue
                n, k = len(idx), feats.shape[1]
                pad = lambda v, dtype: np.concatenate([v, np.zeros(MAX_CELLS - n, dtype)]).astype(dtype)
                x = np.zeros((MAX_CELLS, k), np.float16)
                x[:n] = feats[i].reshape(k, -1)[:, idx].T
                rows["x"].append(x)
                rows["path"].append(pad(maps[t, PATH_CHANNEL].reshape(-1)[idx] * CELL_M, np.float32))
                rows["goal"].append(pad(dist[t].reshape(-1)[idx], np.float32))
                rows["mask"].append(pad(np.ones(n, bool), bool))
                rows["target"].append(int(ep["objectgoal"][t]))
    return {k: np.stack(v) if k != "target" else np.array(v) for k, v in rows.items()}


def scores_regret(table: dict, scores: np.ndarray) -> dict:
    s = np.where(table["mask"], scores, -np.inf)
    pick = s.argmax(1)
    r = np.arange(len(pick))
    goal = np.where(table["mask"], table["goal"], np.inf)
    total = np.where(table["mask"], table["path"] + table["goal"], np.inf)
    rg, rt = goal[r, pick] - goal.min(1), total[r, pick] - total.min(1)
    return {"regret_total": round(float(rt.mean()), 3), "regret_goal": round(float(rg.mean()), 3),
            "best_rate": round(float((rg <= 0.5).mean()), 3)}


def prior_scores(table: dict) -> np.ndarray:
    return -PRIOR_SCALE * table["path"] / CELL_M


def fit_linear(table: dict, cost: str, shared_geometry: bool, l2: float, epochs: int = 40, seed: int = 0):
    """The linear score's weights on standardised features, fitted by cross-entropy: (a scorer of
    tables, the weights per target on the raw features in the head's inner logits (21, K))."""
    x, mask = torch.from_numpy(table["x"]).float(), torch.from_numpy(table["mask"])
    mu = (x * mask[..., None]).sum((0, 1)) / mask.sum()
    sd = torch.sqrt((((x - mu) ** 2) * mask[..., None]).sum((0, 1)) / mask.sum()) + 1e-4
    c = table["path"] + table["goal"] if cost == "total" else table["goal"]
    c = np.where(table["mask"], c, np.inf)
    q = np.exp(-(c - c.min(1, keepdims=True)) / 0.5)
    q = torch.from_numpy(q / q.sum(1, keepdims=True)).float()
    per = x.shape[2] // len(WINDOWS)
    geometry = torch.tensor([i % per >= NUM_CATEGORIES for i in range(x.shape[2])])
    w = torch.zeros(1 if shared_geometry else NUM_CATEGORIES, x.shape[2], requires_grad=True)

    def score(xs, targets, prior):
        weights = w[torch.zeros_like(targets)] * geometry if shared_geometry else w[targets]
        return prior + (((xs - mu) / sd) * weights[:, None, :]).sum(-1)

    opt = torch.optim.Adam([w], lr=0.03)
    gen = torch.Generator().manual_seed(seed)
    targets, prior = torch.from_numpy(table["target"]), torch.from_numpy(prior_scores(table)).float()
    for _ in range(epochs):
        order = torch.randperm(len(x), generator=gen)
        for b in range(0, len(x), 512):
            ix = order[b:b + 512]
            logits = score(x[ix], targets[ix], prior[ix]).masked_fill(~mask[ix], -1e9)
            loss = -(q[ix] * torch.log_softmax(logits, 1)).sum(1).mean() + l2 * (w ** 2).sum()
            opt.zero_grad()
            loss.backward()
            opt.step()

    def scorer(t: dict) -> np.ndarray:
        with torch.no_grad():
            return score(torch.from_numpy(t["x"]).float(), torch.from_numpy(t["target"]),
                         torch.from_numpy(prior_scores(t)).float()).numpy()

    with torch.no_grad():  # per target, on raw features, divided by the head's fixed inverse temperature
        raw = (w * geometry if shared_geometry else w).expand(NUM_CATEGORIES, -1) / sd / HEAD.spatial_scale
    return scorer, raw  # (a constant per target, -w . mu / sd, moves every cell alike: dropped)


def write_context_policy(raw: torch.Tensor, path: str, card: dict) -> None:
    """The untrained prior (Cartesian) with ``raw`` as its context term's weights."""
    from dataclasses import replace

    from beyond.policies.global_policy import GlobalPolicyNet
    from beyond.policies.global_policy_weights import save_global_policy, untrained_global_policy

    prior = untrained_global_policy("cartesian")
    net = GlobalPolicyNet(replace(prior.config, context_windows=WINDOWS))
    net.load_state_dict({**prior.state_dict(), "context_weight": raw.float()})
    save_global_policy(net, path, card)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rollouts", required=True, help="rollout cache (pickle): read if present, else collected")
    ap.add_argument("--train-scenes", type=int, default=160)
    ap.add_argument("--episodes-per-scene", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", required=True, help="results JSON")
    ap.add_argument("--model", action="append", choices=sorted(MODELS), help="fit only these (repeatable)")
    ap.add_argument("--policy-out", help="with one --model: write the prior with its score as the context term")
    args = ap.parse_args()
    models = args.model or list(MODELS)
    if args.policy_out and len(models) != 1:
        ap.error("--policy-out needs exactly one --model")
    torch.set_num_threads(1)
    path = Path(args.rollouts)
    if path.is_file():
        episodes = pickle.loads(path.read_bytes())
    else:
        from beyond.policies.global_policy_weights import untrained_global_policy
        from beyond.rl.goal_head import HeadTrainConfig, collect_parallel, head_datasets

        cfg = HeadTrainConfig(train_scenes=args.train_scenes, episodes_per_scene=args.episodes_per_scene,
                              workers=args.workers)
        train, _ = head_datasets(cfg)
        episodes = collect_parallel(cfg, train, untrained_global_policy(cfg.decoding).state_dict(), 12345, True)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(pickle.dumps(episodes, protocol=4))
    # episodes come in scene order, the same number per scene: the last quarter are held-out scenes
    cut = len(episodes) * 3 // 4
    rng = np.random.default_rng(0)
    fit_on, held_out = decision_table(episodes[:cut], rng), decision_table(episodes[cut:], rng)
    del episodes
    results = {"decisions": {"fit": len(fit_on["target"]), "held_out": len(held_out["target"])},
               "prior": {"fit": scores_regret(fit_on, prior_scores(fit_on)),
                         "held_out": scores_regret(held_out, prior_scores(held_out))}}
    print(json.dumps(results), flush=True)
    for key in models:
        t = time.time()
        scorer, raw = fit_linear(fit_on, *MODELS[key])
        results[key] = {"fit": scores_regret(fit_on, scorer(fit_on)),
                        "held_out": scores_regret(held_out, scorer(held_out)), "seconds": round(time.time() - t)}
        print(json.dumps({key: results[key]}), flush=True)
        if args.policy_out:
            write_context_policy(raw, args.policy_out, {"command": "scripts/frontier_context_probe.py", "model": key,
                                                         "windows": list(WINDOWS), "probe": results})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
