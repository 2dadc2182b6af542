"""Frontier cells: the edge of the explored space, where exploring goes next."""

from __future__ import annotations

import numpy as np

# Metres around the trajectory that count as seen although depth never saw them: the floor at the
# agent's feet is below the camera's view (the frontier agent's and the policy's frontier plane).
SEEN_RADIUS = 1.0


def dilate_square(mask: np.ndarray, radius: int) -> np.ndarray:
    """bool ``mask`` (h, w) grown by a (2 radius + 1)^2 square, by shifted ORs."""
    out = mask.copy()
    for axis in (0, 1):
        acc = out.copy()
        for s in range(1, radius + 1):
            if axis == 0:
                acc[s:] |= out[:-s]
                acc[:-s] |= out[s:]
            else:
                acc[:, s:] |= out[:, :-s]
                acc[:, :-s] |= out[:, s:]
        out = acc
    return out


def frontier_cells(seen: np.ndarray, free: np.ndarray) -> np.ndarray:
    """bool (h, w): cells that are ``seen`` and ``free`` and 4-adjacent to a cell not seen."""
    unseen = ~seen
    near_unseen = np.zeros_like(unseen)
    near_unseen[1:] |= unseen[:-1]
    near_unseen[:-1] |= unseen[1:]
    near_unseen[:, 1:] |= unseen[:, :-1]
    near_unseen[:, :-1] |= unseen[:, 1:]
    return seen & free & near_unseen
