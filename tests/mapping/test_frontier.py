import numpy as np

from beyond.mapping.frontier import frontier_cells


def test_frontier_is_the_free_edge_of_the_seen_space():
    seen = np.zeros((5, 5), bool)
    seen[1:4, 1:4] = True
    free = np.ones_like(seen)
    free[1, 2] = False  # an obstacle on the edge is not a frontier
    f = frontier_cells(seen, free)
    edge = {(r, c) for r in range(1, 4) for c in range(1, 4) if (r, c) != (2, 2)} - {(1, 2)}
    assert set(zip(*np.nonzero(f))) == edge  # the centre touches only seen cells
    assert not frontier_cells(np.ones_like(seen), free).any()  # nothing unseen: no frontier
    assert not frontier_cells(seen, np.zeros_like(seen)).any()  # nothing free: no frontier


def test_square_dilation():
    from beyond.mapping.frontier import dilate_square

    m = np.zeros((7, 7), bool)
    m[3, 3] = True
    assert dilate_square(m, 0).sum() == 1
    d = dilate_square(m, 2)
    assert d[1:6, 1:6].all() and d.sum() == 25  # the 5 x 5 square, corners included
