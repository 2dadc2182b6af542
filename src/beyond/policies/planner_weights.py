"""Local-planner weights on disk: ``{"format", "model_config", "state_dict" (float16), "card"}``,
loaded strictly (another format, architecture or any mismatched tensor is an error naming it)."""

from __future__ import annotations

from pathlib import Path

from beyond.checkpoint import atomic_torch_save, half_state, load_state_strict, read_torch_file
from beyond.policies.planner_net import PlannerNet, PlannerNetConfig

PLANNER_FORMAT = "beyond-planner-weights-v1"
SHIPPED_PLANNER = Path(__file__).resolve().parent / "weights" / "local_planner.pt"


def save_planner(model: PlannerNet, path: str | Path, card: dict | None = None) -> None:
    atomic_torch_save({"format": PLANNER_FORMAT, "model_config": model.config.to_dict(),
                       "state_dict": half_state(model), "card": card or {}}, path)


def planner_from_state(config_dict, state_dict, source: str) -> PlannerNet:
    """A PlannerNet of ``config_dict`` holding exactly ``state_dict`` (strict)."""
    expected = set(PlannerNetConfig().to_dict())
    if not isinstance(config_dict, dict) or set(config_dict) != expected:
        got = sorted(config_dict) if isinstance(config_dict, dict) else type(config_dict).__name__
        raise ValueError(f"{source}: planner config has keys {got}, expected {sorted(expected)} "
                         "(a checkpoint of another architecture)")
    try:
        config = PlannerNetConfig.from_dict(config_dict)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{source}: invalid planner config: {e}") from None
    model = PlannerNet(config)
    load_state_strict(model, state_dict, source)
    return model


def load_planner(path: str | Path = SHIPPED_PLANNER) -> tuple[PlannerNet, dict]:
    """The planner in a weights file (default: the shipped one), in eval mode, and its card."""
    obj = read_torch_file(path, "local-planner weights")
    if obj.get("format") != PLANNER_FORMAT:
        raise ValueError(f"{path}: format {obj.get('format')!r}, expected {PLANNER_FORMAT!r}")
    model = planner_from_state(obj.get("model_config"), obj.get("state_dict"), str(path))
    return model.eval(), dict(obj.get("card") or {})
