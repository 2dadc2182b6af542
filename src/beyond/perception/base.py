"""The perception interface shared by ground-truth and learned segmentation."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Perception(ABC):
    """Turns an observation dict into an (H, W) int16 label image: the goal task id (0-20) of each
    pixel, or -1 for no goal category (walls, floor, clutter, unsure)."""

    required_sensors: frozenset[str] = frozenset()

    def reset(self) -> None:
        """Called before every episode."""

    @abstractmethod
    def labels(self, observations: dict) -> np.ndarray:
        ...

    def stop_confidence(self) -> np.ndarray | None:
        """(H, W) confidence of the last ``segment``'s stop labels (a network's class probability),
        or None where there is none (ground truth): what a wrong STOP rested on, for analysis."""
        return None

    def second_opinion(self, target: int) -> np.ndarray | None:
        """(H, W) bool: the pixels of the last ``segment``ed frame on which a second, independent
        reading also finds ``target`` with the stop labels' confidence, or None where perception
        has none (ground truth). The agent asks only when the stop labels alone would fire the stop
        rule, so a costly second reading is paid on those few steps, not on every step."""
        return None

    def check_stop(self, target: int, pitch: float) -> float | None:
        """A last look at the last ``segment``ed frame before a STOP on ``target`` (camera tilted
        by ``pitch`` rad): the probability that the candidate is one, or None for no check (ground
        truth, no check configured, no candidate region). The agent stops only if it is None or
        at least ``check_threshold``."""
        return None

    check_threshold: float = 0.0

    def segment(self, observations: dict) -> tuple[np.ndarray, np.ndarray]:
        """(labels for the map, labels for the stop decision). A wrong STOP ends the episode
        while a wrong map cell only costs a detour, so a perception may hold the stop decision
        to a stricter confidence; by default both are ``labels``."""
        lab = self.labels(observations)
        return lab, lab
