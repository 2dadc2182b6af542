"""Weights of the recurrent navigation networks on disk: ``{"format", "model_config",
"state_dict" (float16), "card"}``, loaded strictly (another format, architecture or any mismatched
tensor is an error naming it). The local planner (``PlannerNet``) and the end-to-end ObjectNav
baseline (``ObjectNavNet``) have formats of their own, so one is never loaded as the other."""

from __future__ import annotations

from pathlib import Path

from beyond.checkpoint import config_from_dict, load_state_strict, read_weights_file, save_weights_file
from beyond.policies.planner_net import PlannerNet, PlannerNetConfig

PLANNER_FORMAT = "beyond-planner-weights-v1"
OBJECTNAV_FORMAT = "beyond-ddppo-objectnav-weights-v1"
SHIPPED_PLANNER = Path(__file__).resolve().parent / "weights" / "local_planner.pt"
SHIPPED_OBJECTNAV = Path(__file__).resolve().parent / "weights" / "ddppo_objectnav.pt"


def _format_of(model) -> str:
    from beyond.policies.objectnav_net import ObjectNavNet

    return OBJECTNAV_FORMAT if isinstance(model, ObjectNavNet) else PLANNER_FORMAT


def save_planner(model: PlannerNet, path: str | Path, card: dict | None = None) -> None:
    """Saves a PlannerNet or an ObjectNavNet (each under its own format)."""
    save_weights_file(model, path, _format_of(model), card)


def planner_from_state(config_dict, state_dict, source: str, model_class=PlannerNet) -> PlannerNet:
    """A ``model_class`` of ``config_dict`` holding exactly ``state_dict`` (strict)."""
    config = config_from_dict(PlannerNetConfig, config_dict, source, "planner")
    model = model_class(config)
    load_state_strict(model, state_dict, source)
    return model


def load_planner(path: str | Path = SHIPPED_PLANNER) -> tuple[PlannerNet, dict]:
    """The planner in a weights file (default: the shipped one), in eval mode, and its card."""
    return _load(path, PLANNER_FORMAT, PlannerNet, "local-planner weights")


def load_objectnav_net(path: str | Path = SHIPPED_OBJECTNAV):
    """The end-to-end ObjectNav baseline in a weights file (default: the shipped one) and its card."""
    from beyond.policies.objectnav_net import ObjectNavNet

    return _load(path, OBJECTNAV_FORMAT, ObjectNavNet, "ObjectNav DD-PPO weights")


def _load(path, fmt: str, model_class, what: str):
    obj = read_weights_file(path, fmt, what)
    model = planner_from_state(obj.get("model_config"), obj.get("state_dict"), str(path), model_class)
    return model.eval(), dict(obj.get("card") or {})
