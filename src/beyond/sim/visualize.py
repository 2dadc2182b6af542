"""Pictures of what the simulator shows: sensor frames side by side with a top-down map."""

from __future__ import annotations

import numpy as np

from beyond.sim.topdown import topdown_image

# The agent marker: black with a white outline, far from every (bright, saturated) category colour
# of ``category_colours()`` and from the greys of floors and obstacles.
AGENT_COLOUR = (0, 0, 0)
AGENT_OUTLINE = (255, 255, 255)
TRAIL_COLOUR = (30, 30, 220)
VIEW_POINT_COLOUR = (40, 200, 40)


def depth_image(depth: np.ndarray) -> np.ndarray:
    """A normalised depth frame (H, W[, 1]) in [0, 1] as grey RGB, near = bright."""
    d = np.asarray(depth, dtype=np.float32).reshape(depth.shape[0], depth.shape[1])
    g = (255 * (1.0 - np.clip(d, 0, 1))).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=2)


def instance_image(instance: np.ndarray) -> np.ndarray:
    """Instance ids as distinct colours (a deterministic hash of the id)."""
    ids = np.asarray(instance).reshape(instance.shape[0], instance.shape[1]).astype(np.uint32)
    h = (ids * np.uint32(2654435761)) >> np.uint32(8)
    rgb = np.stack([(h >> np.uint32(s)) & np.uint32(255) for s in (0, 8, 16)], axis=2).astype(np.uint8)
    rgb[ids == 0] = 0
    return rgb


class TopDownCanvas:
    """The scene's floor plan, with view points, the trajectory and the agent drawn on it."""

    def __init__(self, scene, resolution: float = 0.05, view_points=None):
        self.base = topdown_image(scene, resolution)  # rows = z, columns = x
        self.origin = np.array(scene.bounds[:2], dtype=np.float64)
        self.res = resolution
        if view_points is not None and len(view_points):
            for x, z in view_points:
                r, c = self._cell(x, z)
                if 0 <= r < self.base.shape[0] and 0 <= c < self.base.shape[1]:
                    self.base[r, c] = VIEW_POINT_COLOUR
        self.trail: list[tuple[int, int]] = []

    def _cell(self, x, z):
        return int((z - self.origin[1]) / self.res), int((x - self.origin[0]) / self.res)

    def draw(self, x: float, z: float, yaw: float, agent: bool = True) -> np.ndarray:
        """The floor plan with the trail so far (this position appended) and, with ``agent``, the
        agent: a black square with a white outline and a heading tick."""
        self.trail.append(self._cell(x, z))
        img = self.base.copy()
        for r, c in self.trail:
            img[max(r - 1, 0):r + 1, max(c - 1, 0):c + 1] = TRAIL_COLOUR
        if agent:
            r, c = self._cell(x, z)
            img[max(r - 4, 0):max(r + 5, 0), max(c - 4, 0):max(c + 5, 0)] = AGENT_OUTLINE
            img[max(r - 3, 0):max(r + 4, 0), max(c - 3, 0):max(c + 4, 0)] = AGENT_COLOUR
            for k in range(1, 10):  # heading
                rr = int(round(r - np.cos(yaw) * k))
                cc = int(round(c - np.sin(yaw) * k))
                if 0 <= rr < img.shape[0] and 0 <= cc < img.shape[1]:
                    img[rr, cc] = AGENT_COLOUR
        return img

    def cell_of(self, x: float, z: float) -> tuple[float, float]:
        """(row, col) of a world point on the floor plan, as floats (cell centres at .5)."""
        return (z - self.origin[1]) / self.res, (x - self.origin[0]) / self.res


def side_by_side(images, height: int) -> np.ndarray:
    """Images scaled (nearest neighbour) to a common height and concatenated horizontally."""
    out = []
    for im in images:
        h, w = im.shape[:2]
        new_w = max(1, int(round(w * height / h)))
        rows = (np.arange(height) * h / height).astype(int)
        cols = (np.arange(new_w) * w / new_w).astype(int)
        out.append(im[rows][:, cols])
    frame = np.concatenate(out, axis=1)
    # Video encoders want even sizes.
    return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]
