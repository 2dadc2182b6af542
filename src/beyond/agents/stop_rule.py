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

from beyond.mapping.semantic_map import camera_rays, focal_length
from beyond.sim.config import SensorConfig


@dataclass(frozen=True)
class StopRuleConfig:
    reach: float = 0.9  # metres; below the 1.0 m view-point radius (lattice spacing 0.1 m), for margin
    min_pixels: int = 30  # target pixels within reach needed (at 640x480; scaled by frame area)
    # Pixels whose points lie lower than this above the floor are not evidence: every goal category
    # stands higher, so a target label there is the floor in front of an object, labelled with it
    # (learned labels spill over object edges; the floor within reach is not the object within reach).
    min_height: float = 0.1

    def __post_init__(self):
        if not 0 < self.reach <= 1.0:
            raise ValueError(f"reach must be in (0, 1.0] metres, got {self.reach}")
        if self.min_pixels < 1:
            raise ValueError(f"min_pixels must be >= 1, got {self.min_pixels}")
        if not 0.0 <= self.min_height < 1.0:
            raise ValueError(f"min_height must be in [0, 1) metres, got {self.min_height}")


def target_horizontal_distances(depth_m: np.ndarray, mask: np.ndarray, hfov_deg: float, pitch: float = 0.0) -> np.ndarray:
    """Horizontal distances from the camera (tilted up by ``pitch`` rad) to the points seen by
    the pixels in ``mask``: a pixel's camera ray (x_c, y_c, 1) scaled by its z-depth d has
    horizontal components d (cos p - y_c sin p) forward and d x_c sideways."""
    v, u = np.nonzero(mask)
    ahead, right = camera_rays(v, u, depth_m.shape, hfov_deg, pitch)
    return depth_m[v, u] * np.sqrt(ahead * ahead + right * right)


def point_heights(depth_m: np.ndarray, mask: np.ndarray, hfov_deg: float, camera_height: float,
                  pitch: float = 0.0) -> np.ndarray:
    """Heights above the floor of the points seen by the pixels in ``mask`` (in ``np.nonzero``
    order): the ray's vertical component is d (sin p + y_c cos p)."""
    v, u = np.nonzero(mask)
    h, w = depth_m.shape
    y_c = (h / 2 - v - 0.5) / focal_length(w, hfov_deg)
    return camera_height + depth_m[v, u] * (math.sin(pitch) + y_c * math.cos(pitch))


class StopRule:
    """The rule for one camera: ``sensor`` is the environment's (field of view, depth range)."""

    def __init__(self, config: StopRuleConfig = StopRuleConfig(), sensor: SensorConfig = SensorConfig()):
        if not isinstance(sensor, SensorConfig):
            raise TypeError(f"sensor must be a SensorConfig, got {type(sensor).__name__}")
        self.config = config
        self.sensor = sensor

    def should_stop(self, depth: np.ndarray, labels: np.ndarray, target: int, pitch: float = 0.0) -> bool:
        """``depth``: the normalised depth observation (H, W[, 1]); ``labels``: (H, W) task ids;
        ``pitch``: the camera's tilt (rad, up positive) when the frame was taken."""
        return self.evidence(depth, labels, target, pitch) is not None

    def evidence(self, depth: np.ndarray, labels: np.ndarray, target: int, pitch: float = 0.0,
                 min_pixels: int | None = None) -> np.ndarray | None:
        """The (H, W) mask of the target pixels within reach when they are enough to STOP, else
        None (``should_stop``'s decision, with what it rests on); ``min_pixels`` overrides the
        config's (a second view that confirms an earlier one)."""
        c, sensor = self.config, self.sensor
        d = np.asarray(depth, dtype=np.float32)
        d = d[..., 0] if d.ndim == 3 else d
        if d.shape != labels.shape:
            raise ValueError(f"depth {d.shape} and labels {labels.shape} differ in shape")
        mask = labels == target
        wanted = c.min_pixels if min_pixels is None else min_pixels
        needed = max(3, int(round(wanted * d.size / (640 * 480))))  # never a lone pixel
        if np.count_nonzero(mask) < needed:
            return None
        # A normalised 0 means "closer than min_depth": count it as min_depth (within reach).
        metres = sensor.depth_as_metres(d)
        near = target_horizontal_distances(metres, mask, sensor.hfov, pitch) <= c.reach
        if c.min_height > 0:
            near &= point_heights(metres, mask, sensor.hfov, sensor.sensor_height, pitch) >= c.min_height
        if int(np.count_nonzero(near)) < needed:
            return None
        out = np.zeros_like(mask)
        v, u = np.nonzero(mask)
        out[v[near], u[near]] = True
        return out

    def agreed_evidence(self, depth: np.ndarray, labels: np.ndarray, target: int, pitch: float,
                        second_opinion, min_pixels: int | None = None) -> tuple[np.ndarray | None, np.ndarray]:
        """``evidence`` with a second opinion: when the frame alone says STOP, the target pixels
        that ``second_opinion(target)`` (an (H, W) bool mask, or None for no opinion) does not
        confirm are unlabelled and the rule is applied again. Returns (the evidence or None, the
        labels it was taken from); the opinion is asked only when the frame alone would fire."""
        frame = self.evidence(depth, labels, target, pitch, min_pixels)
        if frame is None:
            return None, labels
        opinion = second_opinion(target)
        if opinion is None:
            return frame, labels
        labels = np.where(frame & ~opinion, np.int16(-1), labels).astype(labels.dtype, copy=False)
        return self.evidence(depth, labels, target, pitch, min_pixels), labels


def mapped_target_within_reach(target_cells: np.ndarray, occupied: np.ndarray, agent_cell, reach_cells: float,
                               max_checks: int = 64) -> bool:
    """Whether a mapped cell of the target lies within ``reach_cells`` of the agent with a clear
    straight line to it on the map (so not behind a wall). Used to decide when looking up or down
    could bring a target that is within reach, but outside the camera's field of view, into view."""
    from beyond.planning.local_goal import line_of_sight

    r, c = int(agent_cell[0]), int(agent_cell[1])
    k = int(math.ceil(reach_cells))
    h, w = target_cells.shape
    r0, r1, c0, c1 = max(r - k, 0), min(r + k + 1, h), max(c - k, 0), min(c + k + 1, w)
    rr, cc = np.nonzero(target_cells[r0:r1, c0:c1])
    if len(rr) == 0:
        return False
    rr, cc = rr + r0, cc + c0
    d2 = (rr - r) ** 2 + (cc - c) ** 2
    order = np.argsort(d2, kind="stable")
    free = ~occupied | target_cells
    for i in order[:max_checks]:
        if d2[i] > reach_cells * reach_cells:
            break
        if line_of_sight(free, (r, c), (int(rr[i]), int(cc[i]))):
            return True
    return False
