"""Frontier cells: the edge of the explored space, where exploring goes next."""

from __future__ import annotations

import numpy as np
from numba import njit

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


@njit(cache=True)
def bfs_steps(passable: np.ndarray, sr: int, sc: int) -> np.ndarray:
    """int32 (h, w): 4-connected steps from (sr, sc) over the ``passable`` cells; -1 where none
    leads (and on impassable cells other than the start)."""
    h, w = passable.shape
    out = np.full((h, w), -1, np.int32)
    qr = np.empty(h * w, np.int32)
    qc = np.empty(h * w, np.int32)
    out[sr, sc] = 0
    qr[0], qc[0] = sr, sc
    head, tail = 0, 1
    while head < tail:
        r, c = qr[head], qc[head]
        head += 1
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nr, nc = r + dr, c + dc
            if 0 <= nr < h and 0 <= nc < w and out[nr, nc] < 0 and passable[nr, nc]:
                out[nr, nc] = out[r, c] + 1
                qr[tail], qc[tail] = nr, nc
                tail += 1
    return out
