"""Segmentation weights on disk: the shipped file and exports of training runs.

A weights file is a ``torch.save`` dict ``{"format": "beyond-seg-weights-v1", "model_config":
SegModelConfig as a dict, "state_dict": float16 tensors, "card": free-form figures}``, read with
``weights_only=True``. Loading is strict: another format, architecture, class count or any
missing, unexpected or mis-shaped tensor is an error naming the problem; nothing is partially
loaded.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch

from beyond.perception.seg_model import NUM_CLASSES, SegmentationNet, SegModelConfig

WEIGHTS_FORMAT = "beyond-seg-weights-v1"
SHIPPED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "segmentation.pt"


def atomic_torch_save(obj, path: str | Path) -> None:
    """``torch.save`` to a temporary file, then rename: a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def save_weights(model: SegmentationNet, path: str | Path, card: dict | None = None) -> None:
    state = {k: (v.detach().to("cpu", torch.float16) if v.is_floating_point() else v.detach().cpu())
             for k, v in model.state_dict().items()}
    atomic_torch_save({"format": WEIGHTS_FORMAT, "model_config": model.config.to_dict(), "state_dict": state,
                       "card": card or {}}, path)


def read_torch_file(path: str | Path, what: str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} {path} does not exist")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a truncated or foreign file
        raise ValueError(f"{what} {path} is corrupt or not a torch file ({type(e).__name__}: {e})") from None
    if not isinstance(obj, dict):
        raise ValueError(f"{what} {path} holds a {type(obj).__name__}, expected a dict")
    return obj


def model_from_state(config_dict, state_dict, source: str) -> SegmentationNet:
    """A model of ``config_dict`` with exactly ``state_dict`` (strict; errors name ``source``)."""
    expected_keys = set(SegModelConfig().to_dict())
    if not isinstance(config_dict, dict) or set(config_dict) != expected_keys:
        got = sorted(config_dict) if isinstance(config_dict, dict) else type(config_dict).__name__
        raise ValueError(f"{source}: model config has keys {got}, expected {sorted(expected_keys)} "
                         "(a checkpoint of another architecture)")
    try:
        config = SegModelConfig.from_dict(config_dict)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{source}: invalid model config: {e}") from None
    if config.num_classes != NUM_CLASSES:
        raise ValueError(f"{source}: model has {config.num_classes} classes, this version needs {NUM_CLASSES} "
                         "(background + 21 categories)")
    model = SegmentationNet(config)
    own = model.state_dict()
    if not isinstance(state_dict, dict):
        raise ValueError(f"{source}: state_dict is a {type(state_dict).__name__}, expected a dict")
    missing, unexpected = sorted(set(own) - set(state_dict)), sorted(set(state_dict) - set(own))
    if missing or unexpected:
        raise ValueError(f"{source}: weights do not match the architecture: missing {missing[:5]}"
                         f"{' ...' if len(missing) > 5 else ''}, unexpected {unexpected[:5]}"
                         f"{' ...' if len(unexpected) > 5 else ''}")
    for k, v in own.items():
        t = state_dict[k]
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != tuple(v.shape):
            shape = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise ValueError(f"{source}: tensor {k} has shape {shape}, the architecture needs {tuple(v.shape)}")
        if t.is_floating_point() and not torch.isfinite(t).all():
            raise ValueError(f"{source}: tensor {k} holds NaN or inf")
    model.load_state_dict({k: state_dict[k].to(own[k].dtype) for k in own}, strict=True)
    return model


def load_weights(path: str | Path = SHIPPED_WEIGHTS) -> tuple[SegmentationNet, dict]:
    """The model in a weights file (default: the shipped one), in eval mode, and its card."""
    obj = read_torch_file(path, "segmentation weights")
    if obj.get("format") != WEIGHTS_FORMAT:
        raise ValueError(f"{path}: format {obj.get('format')!r}, expected {WEIGHTS_FORMAT!r}")
    model = model_from_state(obj.get("model_config"), obj.get("state_dict"), str(path))
    return model.eval(), dict(obj.get("card") or {})
