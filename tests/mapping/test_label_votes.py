"""Label votes on the semantic map: one vote per frame, cell and label; target_mask needs enough
frames and a share of the strongest rival's votes; votes follow shifts; pixel_cells is update's projection."""

import math

import numpy as np
import pytest

from beyond.mapping import MapConfig, SemanticMap
from beyond.mapping.semantic_map import category_channel

W, H, HFOV = 640, 480, 79.0
F = (W / 2) / math.tan(math.radians(HFOV) / 2)
YC = (H / 2 - np.arange(H) - 0.5) / F
SOFA, BED = 5, 6


def wall(distance: float) -> np.ndarray:
    """Normalised depth of a level fronto-parallel wall ``distance`` m ahead (z-depth = distance)."""
    return np.full((H, W), (distance - 0.5) / 4.5, np.float32)


def block(label: int) -> np.ndarray:
    labels = np.full((H, W), -1, np.int32)
    labels[:, 200:440] = label
    return labels


def test_one_vote_per_frame_and_the_majority_decides():
    m = SemanticMap(MapConfig(label_votes=True))
    d = wall(2.013)
    m.update(d, block(SOFA), [0.0, 0.0], 0.0)
    sofa_cells = m.grid[category_channel(SOFA)] > 0
    inner = sofa_cells & (m.votes[0] == 0)  # cells at the block's edges also get wall points (label -1)
    assert inner.sum() > 10 and (sofa_cells & ~inner).any()
    # Many pixels land in each cell, but one frame gives each (cell, label) one vote.
    assert m.votes[category_channel(SOFA)][sofa_cells].max() == 1
    assert not m.target_mask(SOFA).any()  # one frame is not enough (vote_min_frames 2)
    m.update(d, block(SOFA), [0.0, 0.0], 0.0)
    assert np.array_equal(m.target_mask(SOFA), sofa_cells)  # edge cells: 2 sofa votes of 4
    # Other views call the same place a bed: 2 sofa votes hold against up to 4 (vote_min_share 0.5)
    # inside the block; at its edges the wall's 6 votes (label -1) already outvote them...
    for _ in range(4):
        m.update(d, block(BED), [0.0, 0.0], 0.0)
    assert np.array_equal(m.target_mask(SOFA), inner) and np.array_equal(m.target_mask(BED), sofa_cells)
    # ...a fifth outvotes them; the channel itself still remembers every label ever drawn.
    m.update(d, block(BED), [0.0, 0.0], 0.0)
    assert not m.target_mask(SOFA).any() and np.array_equal(m.target_mask(BED), sofa_cells)
    assert np.array_equal(m.grid[category_channel(SOFA)] > 0, sofa_cells)
    assert int(m.votes[category_channel(BED)][sofa_cells].min()) == 5 and int(m.votes[0][inner].max()) == 0
    assert np.array_equal(m.confirmed(BED, *np.nonzero(sofa_cells)), np.ones(sofa_cells.sum(), bool))


def test_a_rival_label_in_every_view_does_not_outvote():
    """A picture on a wall: every view puts the picture and the wall around it in the same cells."""
    m = SemanticMap(MapConfig(label_votes=True))
    labels = np.full((H, W), -1, np.int32)
    labels[: H // 3, 200:440] = SOFA  # the upper part of the same columns
    for _ in range(2):
        m.update(wall(2.013), labels, [0.0, 0.0], 0.0)
    cells = m.grid[category_channel(SOFA)] > 0
    assert (m.votes[0][cells] == 2).all()  # the wall below voted in both frames too
    assert np.array_equal(m.target_mask(SOFA), cells)


def test_unlabelled_views_outvote_a_one_off_label():
    m = SemanticMap(MapConfig(label_votes=True, vote_min_frames=1))
    d = wall(2.013)
    m.update(d, block(SOFA), [0.0, 0.0], 0.0)
    assert m.target_mask(SOFA).any()
    for _ in range(2):
        m.update(d, block(-1), [0.0, 0.0], 0.0)
        assert m.target_mask(SOFA).any()  # 1 vote against 1, then 2
    m.update(d, block(-1), [0.0, 0.0], 0.0)
    assert not m.target_mask(SOFA).any()


def test_without_votes_the_target_mask_is_the_channel():
    m = SemanticMap(MapConfig())
    m.update(wall(2.013), block(SOFA), [0.0, 0.0], 0.0)
    assert m.votes.size == 1
    with pytest.raises(ValueError, match="label_votes"):
        m.confirmed(SOFA, [0], [0])
    assert m.target_mask(SOFA).any()
    assert np.array_equal(m.target_mask(SOFA), m.grid[category_channel(SOFA)] > 0)


def test_reset_clears_votes():
    m = SemanticMap(MapConfig(label_votes=True, vote_min_frames=1))
    m.update(wall(2.013), block(SOFA), [0.0, 0.0], 0.0)
    m.reset()
    assert m.votes.sum() == 0 and not m.target_mask(SOFA).any()
    m.update(wall(2.013), block(SOFA), [0.0, 0.0], 0.0)  # the first frame after a reset votes
    assert m.target_mask(SOFA).any()


def test_votes_follow_shifts():
    m = SemanticMap(MapConfig(size=64, crop=32, edge_margin=16, label_votes=True, vote_min_frames=1))
    m.update(wall(1.013), block(SOFA), [0.0, 0.0], 0.0)
    before = {tuple(np.round(m.cell_to_episodic(r, c), 6)) for r, c in np.argwhere(m.target_mask(SOFA))}
    m.update(np.zeros((H, W), np.float32), block(-1), [0.9, 0.0], math.pi)  # recentres
    assert m.num_shifts == 1
    after = {tuple(np.round(m.cell_to_episodic(r, c), 6)) for r, c in np.argwhere(m.target_mask(SOFA))}
    assert after == before and len(before) > 0


@pytest.mark.parametrize("pose", [((0.0, 0.0), 0.0, 0.0), ((1.3, -0.7), 0.6, 0.0), ((0.4, 2.1), -2.0, -0.5)])
def test_pixel_cells_is_the_projection_of_update(pose):
    gps, compass, pitch = pose
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.02, 0.6, size=(H, W)).astype(np.float32)
    depth[:5] = 0.0  # no return: left out
    labels = np.full((H, W), -1, np.int32)
    mask = np.zeros((H, W), bool)
    mask[rng.integers(0, H, 40), rng.integers(0, W, 40)] = True
    z = 0.5 + depth * 4.5
    rise = z * (math.sin(pitch) + YC[:, None] * math.cos(pitch))
    mask &= (0.88 + rise > 0.05) & (0.88 + rise < 9.0)  # update draws only this height band
    mask[0, 7] = True
    labels[mask] = SOFA
    m = SemanticMap(MapConfig(min_height=0.05, max_height=9.0))
    m.update(depth, labels, gps, compass, pitch)
    v, u, rows, cols = m.pixel_cells(depth, mask, gps, compass, pitch)
    assert len(v) == np.count_nonzero(mask & (depth > 0))
    assert (0, 7) not in set(zip(v.tolist(), u.tolist()))
    assert set(zip(rows.tolist(), cols.tolist())) == set(map(tuple, np.argwhere(m.grid[category_channel(SOFA)])))


@pytest.mark.parametrize("kwargs", [dict(vote_min_frames=0), dict(vote_min_frames=1.5), dict(vote_min_share=1.5),
                                    dict(vote_min_share=-0.1)])
def test_vote_config_validation(kwargs):
    with pytest.raises(ValueError):
        MapConfig(**kwargs)


def test_outvoted_cells_are_those_most_views_call_something_else():
    m = SemanticMap(MapConfig(label_votes=True))
    d = wall(2.013)
    m.update(d, block(SOFA), [0.0, 0.0], 0.0)
    sofa_cells = m.grid[category_channel(SOFA)] > 0
    inner = sofa_cells & (m.votes[0] == 0)
    # seen once, as a sofa: not confirmed (one frame) but not outvoted either
    assert not m.target_mask(SOFA).any() and not m.outvoted_mask(SOFA)[inner].any()
    m.update(d, block(BED), [0.0, 0.0], 0.0)
    m.update(d, block(BED), [0.0, 0.0], 0.0)
    assert not m.outvoted_mask(SOFA)[inner].any()  # 1 sofa vote against 2: half, not below it
    m.update(d, block(BED), [0.0, 0.0], 0.0)
    assert np.array_equal(m.outvoted_mask(SOFA), sofa_cells)  # 1 against 3
    assert not m.outvoted_mask(BED)[inner].any()
    assert not SemanticMap(MapConfig()).outvoted_mask(SOFA).any()  # no votes, nothing outvoted
