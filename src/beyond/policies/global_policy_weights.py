"""Weights of the global policy on disk: ``{"format", "model_config", "state_dict" (float16),
"card"}``, loaded strictly: another format (e.g. a planner's weights), another architecture, the
other decoding, another crop or any mismatched tensor is an error naming it."""

from __future__ import annotations

from pathlib import Path

from beyond.checkpoint import config_from_dict, load_state_strict, read_weights_file, save_weights_file
from beyond.policies.global_policy import DECODINGS, GlobalPolicyConfig, GlobalPolicyNet

GLOBAL_POLICY_FORMAT = "beyond-global-policy-weights-v1"
_WEIGHTS = Path(__file__).resolve().parent / "weights"
SHIPPED_POLICY = {"cartesian": _WEIGHTS / "beyond_policy_cartesian.pt", "polar": _WEIGHTS / "beyond_policy_polar.pt"}


def save_global_policy(model: GlobalPolicyNet, path: str | Path, card: dict | None = None) -> None:
    save_weights_file(model, path, GLOBAL_POLICY_FORMAT, card)


def load_global_policy(path: str | Path | None, decoding: str | None = None,
                       crop: int | None = None) -> tuple[GlobalPolicyNet, dict]:
    """The policy in a weights file, in eval mode, and its card. ``path`` None: the shipped file
    of ``decoding``. ``decoding`` / ``crop``, when given, must be the checkpoint's."""
    if decoding is not None and decoding not in DECODINGS:
        raise ValueError(f"decoding must be one of {DECODINGS}, got {decoding!r}")
    if path is None:
        if decoding is None:
            raise ValueError("load_global_policy(None) loads the shipped weights: name their decoding")
        path = SHIPPED_POLICY[decoding]
    path = Path(path)
    for d, shipped in SHIPPED_POLICY.items():
        if path.resolve() == shipped and not path.is_file():
            raise FileNotFoundError(f"the shipped {d} global policy {path} does not exist: train it with "
                                    f"`beyond train-policy --decoding {d}`")
    obj = read_weights_file(path, GLOBAL_POLICY_FORMAT, "global-policy weights", " (not a global policy's weights)")
    config = config_from_dict(GlobalPolicyConfig, obj.get("model_config"), str(path), "global policy")
    if decoding is not None and config.decoding != decoding:
        raise ValueError(f"{path}: a checkpoint of the {config.decoding!r} decoding, expected the {decoding!r} "
                         "decoding (their goals mean different things)")
    if crop is not None and config.crop != crop:
        raise ValueError(f"{path}: trained on a {config.crop}-cell crop, expected crop {crop} (MapConfig.crop)")
    model = GlobalPolicyNet(config)
    load_state_strict(model, obj.get("state_dict"), str(path))
    return model.eval(), dict(obj.get("card") or {})


def untrained_global_policy(decoding: str, seed: int = 0) -> GlobalPolicyNet:
    """The shipped architecture of ``decoding``, freshly initialised from ``seed`` (the
    ``prior`` weights of ``agent.global_policy.weights``): its spatial head's built-in rule, the
    nearest frontier by path, with the learned parts at their initial values. The same network
    whatever the caller's random state."""
    import torch

    if decoding not in DECODINGS:
        raise ValueError(f"decoding must be one of {DECODINGS}, got {decoding!r}")
    path = SHIPPED_POLICY[decoding]
    obj = read_weights_file(path, GLOBAL_POLICY_FORMAT, "global-policy weights")
    config = config_from_dict(GlobalPolicyConfig, obj.get("model_config"), str(path), "global policy")
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = GlobalPolicyNet(config)
    return model.eval()
