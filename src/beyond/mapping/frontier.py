"""Frontier cells: the edge of the explored space, where exploring goes next."""

from __future__ import annotations

import numpy as np


def frontier_cells(seen: np.ndarray, free: np.ndarray) -> np.ndarray:
    """bool (h, w): cells that are ``seen`` and ``free`` and 4-adjacent to a cell not seen."""
    unseen = ~seen
    near_unseen = np.zeros_like(unseen)
    near_unseen[1:] |= unseen[:-1]
    near_unseen[:-1] |= unseen[1:]
    near_unseen[:, 1:] |= unseen[:, :-1]
    near_unseen[:, :-1] |= unseen[:, 1:]
    return seen & free & near_unseen
