"""Ground-truth segmentation: the simulator's ``semantic_category`` sensor behind the
Perception interface (the upper bound the learned model is compared with)."""

from __future__ import annotations

import numpy as np

from beyond.perception.base import Perception


class GroundTruthPerception(Perception):
    required_sensors = frozenset({"semantic_category"})

    def labels(self, observations: dict) -> np.ndarray:
        if "semantic_category" not in observations:
            raise KeyError("GroundTruthPerception needs the 'semantic_category' sensor "
                           "(set sensor.semantic_category=true)")
        lab = np.asarray(observations["semantic_category"])
        if lab.ndim == 3:
            lab = lab[..., 0]
        return lab.astype(np.int16, copy=False)
