"""The BEyond policy's ablations on the training's validation protocol (docs/models/beyond_policy.md).

Val scenes 10-19 (inside the tuning range, not the selection scenes 0-9), 4 episodes each, 160x120
frames, ground-truth segmentation; each variant is the shipped policy (or the untrained prior
``--prior DIR`` holds: ``beyond_policy_<decoding>.pt`` of a freshly initialised network) with one
setting changed. One JSON line per variant on stdout and appended to ``--out``.

    python scripts/policy_ablations.py --prior runs/prior --out runs/ablations.jsonl
    python scripts/policy_ablations.py --prior runs/prior --out runs/ablations.jsonl --only none \
        --weights "polar no agreement=polar:runs/policy_polar-noagree-v7/best.pt"
"""

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import torch

from beyond.agents.factory import build_agent
from beyond.config import load_config
from beyond.policies.global_policy import GlobalPolicyNet
from beyond.policies.goal_decoding import DECODINGS
from beyond.policies.global_policy_weights import load_global_policy, save_global_policy
from beyond.rl.train_policy import PolicyTrainConfig, env_config_for, evaluate_policy
from beyond.rl.trainer import mean_episode_metrics
from beyond.sim.config import EpisodeConfig
from beyond.sim.env import ObjectNavEnv
from beyond.sim.episodes import generate_dataset

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "policy.yaml"
# (name, decoding, which weights, PolicyTrainConfig changes, decision interval)
VARIANTS = [
    ("cartesian trained k1", "cartesian", "trained", {}, 1),
    ("cartesian trained k10", "cartesian", "trained", {}, 10),
    ("cartesian prior k1", "cartesian", "prior", {}, 1),
    ("cartesian prior k10", "cartesian", "prior", {}, 10),
    ("cartesian trained k1 nohandover", "cartesian", "trained", {"target_handover": False}, 1),
    ("cartesian trained k1 greedy", "cartesian", "trained", {"local_planner": "greedy"}, 1),
    ("cartesian prior k10 greedy", "cartesian", "prior", {"local_planner": "greedy"}, 10),
    ("cartesian prior k1 greedy", "cartesian", "prior", {"local_planner": "greedy"}, 1),
    ("polar trained k1", "polar", "trained", {}, 1),
    ("polar trained k1 direct", "polar", "trained", {"polar_planning": "direct"}, 1),
    ("polar prior k1", "polar", "prior", {}, 1),
    ("polar prior k10", "polar", "prior", {}, 10),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--prior", required=True, help="directory for the untrained networks (made if missing)")
    ap.add_argument("--out", required=True, help="JSON lines file, appended to")
    ap.add_argument("--only", action="append", metavar="VARIANT",
                    help="run only these variants (repeatable; names as in VARIANTS, or frontier, frontier+planner)")
    ap.add_argument("--weights", action="append", default=[], metavar="NAME=DECODING:PATH",
                    help="also evaluate these policy weights with the default settings, a decision every step "
                         "(e.g. a run trained without the oracle-agreement term)")
    args = ap.parse_args()
    extra = []
    for item in args.weights:
        name, sep, rest = item.partition("=")
        decoding, sep2, path = rest.partition(":")
        if not (sep and sep2 and name and decoding in DECODINGS and path):
            ap.error(f"--weights wants NAME={'|'.join(DECODINGS)}:PATH, got {item!r}")
        extra.append((name, decoding, load_global_policy(path, decoding=decoding)[0]))
    wanted = lambda name: args.only is None or name in args.only  # noqa: E731
    val = generate_dataset(EpisodeConfig(split="val", num_scenes=10, first_scene=10, episodes_per_scene=4, seed=0),
                           progress=False)
    base = {d: load_config(PolicyTrainConfig, CONFIG, [f"train.decoding={d}"]) for d in ("cartesian", "polar")}
    trained = {d for name, d, which, _, _ in VARIANTS if which == "trained" and wanted(name)}
    nets = {"trained": {d: load_global_policy(None, decoding=d)[0] for d in trained}, "prior": {}}
    for d, cfg in base.items():
        path = Path(args.prior) / f"beyond_policy_{d}.pt"
        if not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            torch.manual_seed(0)
            save_global_policy(GlobalPolicyNet(cfg.net), path, {"what": "untrained: the spatial head's prior only"})
        nets["prior"][d] = load_global_policy(path, decoding=d)[0]
    with open(args.out, "a") as out:
        def record(name, metrics):
            line = json.dumps(dict(metrics, variant=name, time=time.strftime("%T")))
            print(line, flush=True)
            out.write(line + "\n")
            out.flush()

        for name, d, which, changes, k in VARIANTS:
            if not wanted(name):
                continue
            record(name, evaluate_policy(nets[which][d], val, replace(base[d], **changes), None, decision_interval=k))
        for name, d, net in extra:
            record(name, evaluate_policy(net, val, base[d], None, decision_interval=1))
        env_cfg = env_config_for(base["cartesian"])
        env = ObjectNavEnv(replace(env_cfg, sensor=replace(env_cfg.sensor, semantic_category=True)), dataset=val)
        for agent in ("frontier", "frontier+planner"):
            if not wanted(agent):
                continue
            record(agent, mean_episode_metrics(build_agent(agent, env=env_cfg), env, None))


if __name__ == "__main__":
    main()
