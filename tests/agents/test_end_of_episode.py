"""The last-step rule of the modular agents (ModularAgentConfig.last_step_stop, agent.last_step_stop)."""

import numpy as np
import pytest

from beyond.agents.factory import AgentConfig, build_agent
from beyond.agents.frontier import FrontierAgent
from beyond.agents.modular import ModularAgentConfig
from beyond.perception.base import Perception
from beyond.sim.actions import STOP
from beyond.sim.config import TaskConfig

H, W = 48, 64
TARGET = 3


class MappedButNeverSure(Perception):
    """Map labels that see the target everywhere (or, with ``mapped=False``, nothing), stop labels
    that see nothing (a learned perception not sure enough of it to stop)."""

    def __init__(self, mapped: bool = True):
        self.mapped = mapped

    def labels(self, observations):
        return np.full((H, W), TARGET if self.mapped else -1, np.int16)

    def segment(self, observations):
        return self.labels(observations), np.full((H, W), -1, np.int16)


def _run(config: ModularAgentConfig, max_steps: int, perception=None) -> list[int]:
    """The actions of a frontier agent facing a wall 0.8 m ahead (within reach) until STOP or the step limit."""
    obs = {"depth": np.full((H, W, 1), (0.8 - 0.5) / 4.5, np.float32), "gps": np.zeros(2, np.float32),
           "compass": np.zeros(1, np.float32), "objectgoal": np.array([TARGET]), "rgb": np.zeros((H, W, 3), np.uint8)}
    agent = FrontierAgent(perception=perception or MappedButNeverSure(), task=TaskConfig(max_steps=max_steps),
                          config=config)
    agent.reset()
    actions = []
    while len(actions) < max_steps and STOP not in actions:
        actions.append(agent.act(obs)["action"])
    return actions


def test_the_last_step_stops_next_to_a_mapped_target_and_only_there():
    actions = _run(ModularAgentConfig(last_step_stop=True), max_steps=10)
    assert len(actions) == 10 and actions[-1] == STOP and STOP not in actions[:-1]
    # off (the default): the stop labels never fire, the episode runs out
    assert STOP not in _run(ModularAgentConfig(), max_steps=10)
    # nothing mapped: nothing to stop at, even on the last step
    assert STOP not in _run(ModularAgentConfig(last_step_stop=True), max_steps=10,
                            perception=MappedButNeverSure(mapped=False))


def test_the_agent_config_reaches_both_modular_agents_and_bad_values_are_named():
    for name in ("frontier", "beyond"):
        assert build_agent(name, config=AgentConfig(last_step_stop=True)).config.last_step_stop
        assert not build_agent(name).config.last_step_stop
    with pytest.raises(ValueError, match="agent.last_step_stop"):
        AgentConfig(last_step_stop="yes")
    with pytest.raises(ValueError, match="last_step_stop"):
        ModularAgentConfig(last_step_stop=1)
