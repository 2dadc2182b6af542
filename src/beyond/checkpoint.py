"""Torch files on disk, for every model of the project: atomic writes, checked reads, strict loads.

A reader never sees half a file (write to a temporary name, then rename), a file that is not a
torch dict is an error naming it, and a state dict whose keys, shapes or values do not fit the
model is an error naming the tensors: nothing is partially loaded (SPEC.md section 6.8).
"""

from __future__ import annotations

import os
from pathlib import Path

import torch


def atomic_torch_save(obj, path: str | Path) -> None:
    """``torch.save`` to a temporary file, then rename: a reader never sees half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def read_torch_file(path: str | Path, what: str) -> dict:
    """The dict saved in ``path`` (``weights_only``); ``what`` names the file in errors."""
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


def load_state_strict(model: torch.nn.Module, state_dict, source: str) -> None:
    """Loads ``state_dict`` into ``model`` only if it has exactly the model's tensors, of the
    model's shapes and finite; otherwise a ValueError naming ``source`` and the tensors."""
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


def half_state(model: torch.nn.Module) -> dict:
    """The model's state dict on the CPU with floating tensors as float16 (shipped weights)."""
    return {k: (v.detach().to("cpu", torch.float16) if v.is_floating_point() else v.detach().cpu())
            for k, v in model.state_dict().items()}


# ---- shipped weights: {"format", "model_config", "state_dict" (float16), "card"} ------------------
def save_weights_file(model: torch.nn.Module, path: str | Path, fmt: str, card: dict | None = None) -> None:
    """Writes ``model`` (which has a ``config`` with ``to_dict``) in the shipped-weights layout,
    atomically, under the format name ``fmt``."""
    atomic_torch_save({"format": fmt, "model_config": model.config.to_dict(), "state_dict": half_state(model),
                       "card": card or {}}, path)


def read_weights_file(path: str | Path, fmt: str, what: str, hint: str = "") -> dict:
    """The dict of a weights file of format ``fmt`` (``what`` names it in errors; ``hint`` is
    added to the message of another format)."""
    obj = read_torch_file(path, what)
    if obj.get("format") != fmt:
        raise ValueError(f"{path}: format {obj.get('format')!r}, expected {fmt!r}{hint}")
    return obj


def config_from_dict(config_cls, config_dict, source: str, what: str):
    """``config_cls.from_dict(config_dict)`` if it has exactly the class's keys (those the class
    lists in ``ADDED_KEYS`` may be missing: files written before them) and valid values; otherwise
    a ValueError naming ``source`` and ``what`` config it is."""
    expected = set(config_cls().to_dict())
    # keys a config class added later (``ADDED_KEYS``) may be missing from older files, and only those
    added = set(getattr(config_cls, "ADDED_KEYS", ()))
    if not isinstance(config_dict, dict) or not (expected - added <= set(config_dict) <= expected):
        got = sorted(config_dict) if isinstance(config_dict, dict) else type(config_dict).__name__
        raise ValueError(f"{source}: {what} config has keys {got}, expected {sorted(expected)} "
                         "(a checkpoint of another architecture)")
    try:
        return config_cls.from_dict(config_dict)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{source}: invalid {what} config: {e}") from None
