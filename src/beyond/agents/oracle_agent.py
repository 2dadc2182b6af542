"""The greedy shortest-path oracle as an agent: the upper bound every result is compared with."""

from __future__ import annotations

from beyond.agents.base import GroundTruthAgent
from beyond.sim.oracle_rollout import oracle_for


class OracleAgent(GroundTruthAgent):
    """Follows the ground-truth geodesic field to the nearest goal view point, then STOPs."""

    name = "oracle"

    def reset(self) -> None:
        self._oracle = None

    def act(self, observations: dict) -> dict:
        if getattr(self, "task", None) is None:
            raise RuntimeError("OracleAgent needs bind_ground_truth(task) before act()")
        if self._oracle is None:
            self._oracle = oracle_for(self.task)
        s = self.task.agent_state
        return {"action": int(self._oracle.act(s.position[0], s.position[2], s.yaw))}
