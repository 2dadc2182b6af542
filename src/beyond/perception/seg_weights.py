"""Segmentation weights on disk: the shipped file and exports of training runs.

A weights file is a ``torch.save`` dict ``{"format": "beyond-seg-weights-v1", "model_config":
SegModelConfig as a dict, "state_dict": float16 tensors, "card": free-form figures}``, read with
``weights_only=True``. Loading is strict: another format, architecture, class count or any
missing, unexpected or mis-shaped tensor is an error naming the problem; nothing is partially
loaded.
"""

from __future__ import annotations

from pathlib import Path

from beyond.checkpoint import config_from_dict, load_state_strict, read_weights_file, save_weights_file
from beyond.perception.seg_model import NUM_CLASSES, SegmentationNet, SegModelConfig

WEIGHTS_FORMAT = "beyond-seg-weights-v1"
SHIPPED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "segmentation.pt"


def save_weights(model: SegmentationNet, path: str | Path, card: dict | None = None) -> None:
    save_weights_file(model, path, WEIGHTS_FORMAT, card)


def model_from_state(config_dict, state_dict, source: str) -> SegmentationNet:
    """A model of ``config_dict`` with exactly ``state_dict`` (strict; errors name ``source``)."""
    config = config_from_dict(SegModelConfig, config_dict, source, "model")
    if config.num_classes != NUM_CLASSES:
        raise ValueError(f"{source}: model has {config.num_classes} classes, this version needs {NUM_CLASSES} "
                         "(background + 21 categories)")
    model = SegmentationNet(config)
    load_state_strict(model, state_dict, source)
    return model


def load_weights(path: str | Path = SHIPPED_WEIGHTS) -> tuple[SegmentationNet, dict]:
    """The model in a weights file (default: the shipped one), in eval mode, and its card."""
    obj = read_weights_file(path, WEIGHTS_FORMAT, "segmentation weights")
    model = model_from_state(obj.get("model_config"), obj.get("state_dict"), str(path))
    return model.eval(), dict(obj.get("card") or {})
