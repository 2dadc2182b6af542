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
