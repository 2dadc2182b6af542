"""A second view before a STOP (ModularAgentConfig.confirm_stop, agent.perception.confirm_stop)."""

import numpy as np
import pytest

from beyond.agents.beyond_agent import BeyondAgent
from beyond.agents.factory import AgentConfig, PerceptionConfig, build_agent
from beyond.agents.frontier import FrontierAgent
from beyond.agents.modular import ModularAgentConfig
from beyond.agents.stop_rule import StopRuleConfig
from beyond.mapping.semantic_map import category_channel
from beyond.perception.base import Perception
from beyond.sim.actions import STOP, TURN_LEFT, TURN_RIGHT
from beyond.sim.config import TaskConfig

H, W = 48, 64
TARGET = 3


class Scripted(Perception):
    """Labels the target on the columns ``columns[k]`` of the k-th frame (the last entry repeats;
    an entry may also be a (rows, columns) pair of slices)."""

    def __init__(self, columns):
        self.columns = columns
        self.frame = 0

    def reset(self):
        self.frame = 0

    def labels(self, observations):
        cols = self.columns[min(self.frame, len(self.columns) - 1)]
        self.frame += 1
        out = np.full((H, W), -1, np.int16)
        out[cols if isinstance(cols, tuple) else (slice(None), cols)] = TARGET
        return out


def _observation() -> dict:
    """A wall 0.8 m ahead (within the stop rule's reach); the pose never changes."""
    return {"depth": np.full((H, W, 1), (0.8 - 0.5) / 4.5, np.float32), "gps": np.zeros(2, np.float32),
            "compass": np.zeros(1, np.float32), "objectgoal": np.array([TARGET]), "rgb": np.zeros((H, W, 3), np.uint8)}


def _agent(columns, confirm=True, cls=FrontierAgent, max_steps=50, stop_config=StopRuleConfig(), **config):
    agent = cls(perception=Scripted(columns), task=TaskConfig(max_steps=max_steps), stop_config=stop_config,
                config=ModularAgentConfig(confirm_stop=confirm, **config))
    agent.reset()
    return agent


def _actions(agent, n) -> list[int]:
    out = []
    while len(out) < n and STOP not in out:
        out.append(agent.act(_observation())["action"])
    return out


ALL, RIGHT_HALF, NONE = slice(0, W), slice(W // 2, W), slice(0, 0)


def test_a_stop_that_the_second_view_confirms():
    assert _actions(_agent([ALL], confirm=False), 5) == [STOP]  # off: STOP on the frame that fired
    agent = _agent([RIGHT_HALF])
    assert _actions(agent, 5) == [TURN_RIGHT, STOP]  # turned toward the pixels that fired
    assert agent.stop_evidence["confirmed"] and agent.unconfirmed_stops == 0
    assert _actions(_agent([slice(0, W // 2 - 4)]), 5) == [TURN_LEFT, STOP]
    # BEyond shares the behaviour
    assert _actions(_agent([ALL], cls=BeyondAgent), 5)[-1] == STOP


def test_an_unconfirmed_stop_sets_its_cells_aside_for_the_rule_and_the_selector():
    # fires, the second view sees nothing, then the same place is labelled again from the same pose
    agent = _agent([ALL, NONE, ALL])
    actions = _actions(agent, 6)
    assert actions[0] in (TURN_LEFT, TURN_RIGHT) and STOP not in actions
    assert agent.unconfirmed_stops == 1
    aside = agent._set_aside_mask()
    target_cells = agent.map.grid[category_channel(TARGET)] > 0
    assert aside.any() and (target_cells & ~aside).sum() == 0  # every mapped target cell set aside
    assert (agent.goal_selector._rejected & target_cells).sum() == target_cells.sum()
    # without the confirmation the same frames STOP at once
    assert _actions(_agent([ALL, NONE, ALL], confirm=False), 6) == [STOP]


# columns within reach (0.9 m) of a wall 0.8 m ahead, on either side of the centre (64 px, 79 deg)
RIGHT, LEFT = slice(36, 52), slice(12, 28)


def test_after_its_attempts_the_rule_stops_on_the_first_view():
    # vetoed on the right (the step after the veto is another behaviour's); then the left fires,
    # on cells never set aside
    actions = _actions(_agent([RIGHT, NONE, LEFT], confirm_radius=0.0), 6)
    assert len(actions) == 3 and actions[0] == TURN_RIGHT and actions[2] == STOP
    agent = _agent([RIGHT, NONE, LEFT], confirm_radius=0.0, confirm_attempts=2)
    actions = _actions(agent, 6)
    assert len(actions) == 4 and actions[0] == TURN_RIGHT and actions[2:] == [TURN_LEFT, STOP]
    assert agent.stop_evidence["confirmed"] and agent.unconfirmed_stops == 1


def test_set_aside_cells_are_released_after_confirm_release_steps():
    agent = _agent([ALL, NONE, ALL], confirm_release=3)
    actions = _actions(agent, 8)
    # vetoed on step 2; the same cells fire again (without a second view) on step 5, once released
    assert len(actions) == 5 and actions[-1] == STOP and agent.unconfirmed_stops == 1
    assert not agent.goal_selector._rejected.any()
    assert STOP not in _actions(_agent([ALL, NONE, ALL], confirm_release=0), 8)  # 0: for good


def test_the_second_view_needs_a_share_of_the_first_views_pixels():
    # 3000 px at 640x480 are 30 here; the second view shows 20 target pixels within reach
    rule = StopRuleConfig(min_pixels=3000)
    few = (slice(20, 25), slice(30, 34))
    assert _actions(_agent([ALL, few], stop_config=rule), 5)[-1] == STOP  # half: 15 needed
    agent = _agent([ALL, few], stop_config=rule, confirm_pixels_share=1.0)
    assert STOP not in _actions(agent, 5) and agent.unconfirmed_stops == 1


def test_no_confirmation_turn_on_the_last_step():
    agent = _agent([ALL], max_steps=1)
    assert _actions(agent, 3) == [STOP] and "confirmed" not in agent.stop_evidence


def test_the_key_applies_to_learned_labels_only_and_bad_values_are_named():
    for name in ("frontier+learned", "beyond+learned"):  # on by default with learned labels
        assert build_agent(name).config.confirm_stop
        assert not build_agent(name, config=AgentConfig(perception=PerceptionConfig(confirm_stop=False))) \
            .config.confirm_stop
    for name in ("frontier", "beyond"):  # never with ground truth
        assert not build_agent(name, config=AgentConfig(perception=PerceptionConfig(confirm_stop=True))) \
            .config.confirm_stop
    with pytest.raises(ValueError, match="confirm_stop"):
        PerceptionConfig(confirm_stop="yes")
    with pytest.raises(ValueError, match="confirm_stop"):
        ModularAgentConfig(confirm_stop=1)
    with pytest.raises(ValueError, match="confirm_radius"):
        ModularAgentConfig(confirm_radius=-0.1)
    for share in (0.0, 1.5):
        with pytest.raises(ValueError, match="confirm_pixels_share"):
            ModularAgentConfig(confirm_pixels_share=share)
    for key in ("confirm_attempts", "confirm_release"):
        with pytest.raises(ValueError, match=key):
            ModularAgentConfig(**{key: -1})
