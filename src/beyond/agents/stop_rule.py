"""The stop rule every agent shares: STOP when an instance of the target is in view and within reach.

Habitat counts an episode as a success when STOP is called within 0.1 m of a goal *view point*:
a navigable position within 1 m of the object from which it can be seen. The original BEyond
system left STOP to a PointNav planner that knew nothing of the target (SPEC.md section 6.1).
Here the decision is made from the observations: enough target pixels in the current frame
whose back-projected points are within ``reach`` (horizontal distance, metres) of the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StopRuleConfig:
    reach: float = 0.8  # metres; below the 1.0 m view-point radius, for margin
    min_pixels: int = 30  # target pixels within reach needed (at 640x480; scaled by frame area)
    min_depth: float = 0.5
    max_depth: float = 5.0

    def __post_init__(self):
        if not 0 < self.reach <= 1.0:
            raise ValueError(f"reach must be in (0, 1.0] metres, got {self.reach}")
        if self.min_pixels < 1:
            raise ValueError(f"min_pixels must be >= 1, got {self.min_pixels}")


def target_horizontal_distances(depth_m: np.ndarray, mask: np.ndarray, hfov_deg: float) -> np.ndarray:
    """Horizontal distances from a level camera to the points seen by the pixels in ``mask``."""
    h, w = depth_m.shape
    f = (w / 2) / math.tan(math.radians(hfov_deg) / 2)
    v, u = np.nonzero(mask)
    x_c = (u + 0.5 - w / 2) / f
    d = depth_m[v, u]
    return d * np.sqrt(1.0 + x_c * x_c)


class StopRule:
    def __init__(self, config: StopRuleConfig = StopRuleConfig()):
        self.config = config

    def should_stop(self, depth: np.ndarray, labels: np.ndarray, target: int, hfov_deg: float) -> bool:
        """``depth``: the normalised depth observation (H, W[, 1]); ``labels``: (H, W) task ids."""
        c = self.config
        d = np.asarray(depth, dtype=np.float32)
        d = d[..., 0] if d.ndim == 3 else d
        if d.shape != labels.shape:
            raise ValueError(f"depth {d.shape} and labels {labels.shape} differ in shape")
        mask = labels == target
        needed = max(3, int(round(c.min_pixels * d.size / (640 * 480))))  # never a lone pixel
        if np.count_nonzero(mask) < needed:
            return False
        # A normalised 0 means "closer than min_depth": count it as min_depth (within reach).
        metres = c.min_depth + d * (c.max_depth - c.min_depth)
        near = target_horizontal_distances(metres, mask, hfov_deg) <= c.reach
        return int(np.count_nonzero(near)) >= needed
