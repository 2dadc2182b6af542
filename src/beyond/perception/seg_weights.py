"""Segmentation weights on disk: the shipped file and exports of training runs.

A weights file is a ``torch.save`` dict ``{"format": "beyond-seg-weights-v1", "model_config":
SegModelConfig as a dict, "state_dict": float16 tensors, "card": free-form figures}``, read with
``weights_only=True``. Loading is strict: another format, architecture, class count or any
missing, unexpected or mis-shaped tensor is an error naming the problem; nothing is partially
loaded.
"""

from __future__ import annotations

from pathlib import Path

from beyond.checkpoint import atomic_torch_save, half_state, load_state_strict, read_torch_file
from beyond.perception.seg_model import NUM_CLASSES, SegmentationNet, SegModelConfig

WEIGHTS_FORMAT = "beyond-seg-weights-v1"
SHIPPED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "segmentation.pt"


def save_weights(model: SegmentationNet, path: str | Path, card: dict | None = None) -> None:
    state = half_state(model)
    atomic_torch_save({"format": WEIGHTS_FORMAT, "model_config": model.config.to_dict(), "state_dict": state,
                       "card": card or {}}, path)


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
    load_state_strict(model, state_dict, source)
    return model


def load_weights(path: str | Path = SHIPPED_WEIGHTS) -> tuple[SegmentationNet, dict]:
    """The model in a weights file (default: the shipped one), in eval mode, and its card."""
    obj = read_torch_file(path, "segmentation weights")
    if obj.get("format") != WEIGHTS_FORMAT:
        raise ValueError(f"{path}: format {obj.get('format')!r}, expected {WEIGHTS_FORMAT!r}")
    model = model_from_state(obj.get("model_config"), obj.get("state_dict"), str(path))
    return model.eval(), dict(obj.get("card") or {})
