"""Score global-policy weights on the training's own validation protocol (the ship decision).

The first N episodes of val scenes 0-9 as ``beyond train-policy`` selects on them (160x120 frames,
ground-truth segmentation, the Gaussian's mean), one JSON line per weights file; ``shipped`` stands
for the packaged weights of the decoding, ``prior`` for the untrained network:

    python scripts/score_policy.py polar 40 shipped runs/policy_polar-v8/best.pt
"""

import argparse
import json

from beyond.cli import DEFAULT_POLICY_CONFIG
from beyond.config import load_config
from beyond.policies.global_policy_weights import load_global_policy, untrained_global_policy
from beyond.policies.goal_decoding import DECODINGS
from beyond.rl.train_policy import PolicyTrainConfig, evaluate_policy
from beyond.sim.episodes import selection_val_dataset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("decoding", choices=DECODINGS)
    ap.add_argument("episodes", type=int, help="validation episodes (the training's val_episodes)")
    ap.add_argument("weights", nargs="+", help="weights files, 'shipped' or 'prior'")
    args = ap.parse_args()
    config = load_config(PolicyTrainConfig, DEFAULT_POLICY_CONFIG,
                         [f"train.decoding={args.decoding}", f"train.val_episodes={args.episodes}"])
    # the training's selection episodes alone (datasets_for would also generate the train split)
    val = selection_val_dataset(config.val_first_scene, config.val_scenes, config.val_episodes, config.seed)
    for path in args.weights:
        if path == "prior":  # the untrained network of the shipped architecture (agent.global_policy.weights=prior)
            model = untrained_global_policy(args.decoding)
        else:
            model = load_global_policy(None if path == "shipped" else path, decoding=args.decoding)[0]
        print(json.dumps({"weights": path, **evaluate_policy(model, val, config, args.episodes)}), flush=True)


if __name__ == "__main__":
    main()
