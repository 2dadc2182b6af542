"""The stop check: the candidate region, its crop and features, the weights file, the training
loop on a separable toy set, and the agent's veto."""

import math

import numpy as np
import pytest
import torch

from beyond.perception.seg_model import NUM_CLASSES
from beyond.perception.stop_check import (NUM_FEATURES, StopCheck, StopCheckConfig, StopCheckNet, TrainCheckConfig,
                                          candidate_region, check_figures, load_check_weights, region_crop,
                                          region_features, save_check_weights, train_stop_check)
from beyond.sim.config import SensorConfig

SENSOR = SensorConfig(width=64, height=48)


def _wall(metres: float) -> np.ndarray:
    return np.full((48, 64), metres, np.float32)


def test_the_region_is_the_targets_stop_labels_near_and_above_the_floor():
    labels = np.full((48, 64), -1, np.int16)
    labels[10:30, 20:40] = 3
    cfg = StopCheckConfig(reach=1.5, min_pixels=300)
    region = candidate_region(_wall(1.0), labels, 3, 0.0, SENSOR, cfg)
    assert region is not None and region.sum() == 400 and region[10:30, 20:40].all()
    assert candidate_region(_wall(1.0), labels, 4, 0.0, SENSOR, cfg) is None  # another target
    assert candidate_region(_wall(2.5), labels, 3, 0.0, SENSOR, cfg) is None  # beyond reach
    # the bottom rows of a wall 1 m ahead are 0.3-0.4 m above the floor: below a 0.5 m minimum
    low = np.full((48, 64), -1, np.int16)
    low[44:, :] = 3
    assert candidate_region(_wall(1.0), low, 3, 0.0, SENSOR, StopCheckConfig(min_pixels=10, min_height=0.5)) is None
    assert candidate_region(_wall(1.0), low, 3, 0.0, SENSOR, StopCheckConfig(min_pixels=10, min_height=0.1)) is not None


def test_the_crop_is_centred_on_the_region_and_zero_outside_the_frame():
    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[:, :32] = 200
    region = np.zeros((48, 64), bool)
    region[0:16, 0:16] = True  # a corner: most of the crop square lies outside the frame
    crop = region_crop(rgb, np.full((48, 64), 0.5, np.float32), region, 16)
    assert crop.shape == (5, 16, 16) and crop.dtype == np.uint8
    assert crop[4].max() == 255 and crop[4, 0, 0] == 0  # the mask is in it; the corner outside is 0
    assert crop[3].max() == 128  # depth 0.5 -> 128 inside the frame, 0 outside
    assert crop[0, 0, 0] == 0 and crop[0, 15, 15] == 200


def test_the_features_are_the_regions_size_in_metres():
    region = np.zeros((48, 64), bool)
    region[:, 16:48] = True  # half the width of a wall 2 m ahead
    f = region_features(_wall(2.0), region, SENSOR, 0.0)
    assert f.shape == (NUM_FEATURES,)
    half_width = 2.0 * math.tan(math.radians(SENSOR.hfov) / 2)  # the wall's half width in view
    assert f[3] == pytest.approx(half_width * 0.9, rel=0.05)  # 5-95 % of a half-width span
    assert f[4] == pytest.approx(0.5)
    assert f[0] < SENSOR.sensor_height < f[1]


def test_weights_round_trip_and_bad_files_are_named_errors(tmp_path):
    torch.manual_seed(0)
    model = StopCheckNet(StopCheckConfig(crop=16, widths=(4, 4, 4, 4))).eval()
    path = tmp_path / "check.pt"
    save_check_weights(model, path, {"threshold": 0.3})
    loaded, card = load_check_weights(path)
    assert card == {"threshold": 0.3} and loaded.config == model.config
    x, f = torch.randint(0, 255, (2, 5, 16, 16), dtype=torch.uint8), torch.randn(2, NUM_FEATURES)
    with torch.no_grad():
        assert torch.allclose(model(x, f), loaded(x, f), atol=2e-2)  # float16 storage
    (tmp_path / "bad.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="bad.pt.*not a readable"):
        load_check_weights(tmp_path / "bad.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="format 'other'"):
        load_check_weights(tmp_path / "other.pt")
    blob = torch.load(path, weights_only=True)
    blob["state_dict"].pop(next(iter(blob["state_dict"])))
    torch.save(blob, tmp_path / "partial.pt")
    with pytest.raises(ValueError, match="do not match"):
        load_check_weights(tmp_path / "partial.pt")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_check_weights(tmp_path / "missing.pt")


def _toy(n: int, rng) -> dict:
    """Regions whose class shows in the crop's brightness: class 1 bright, class 2 dark; the
    stop labels said class 1 for all, so the dark ones are the wrong regions."""
    labels = rng.integers(1, 3, n)
    crops = np.zeros((n, 5, 16, 16), np.uint8)
    crops[:, :3] = np.where(labels == 1, 220, 30)[:, None, None, None]
    crops[:, 4] = 255
    return {"crops": crops, "features": rng.normal(size=(n, NUM_FEATURES)).astype(np.float32),
            "labels": labels.astype(np.int64), "targets": np.ones(n, np.int64)}


def test_training_learns_a_separable_toy_set_and_the_threshold_vetoes_the_wrong_regions():
    rng = np.random.default_rng(0)
    train, val = _toy(512, rng), _toy(128, rng)
    model, history = train_stop_check(train, val, TrainCheckConfig(epochs=4, batch_size=32, lr=3e-3),
                                      StopCheckConfig(crop=16, widths=(8, 8, 8, 8)), progress=False)
    last = history[-1]
    assert len(history) == 4 and last["accuracy"] > 0.95
    assert last["kept_right"] >= 0.95 and last["vetoed_wrong"] > 0.95
    figures = check_figures(model, val, threshold=1.0)  # nothing is that sure: every region vetoed
    assert figures["kept_right"] == 0.0 and figures["vetoed_wrong"] == 1.0


class _Sure(torch.nn.Module):
    """A check that gives class ``k`` probability ~1 whatever it sees."""

    def __init__(self, k):
        super().__init__()
        self.k, self.config = k, StopCheckConfig(crop=16, widths=(4, 4, 4, 4), min_pixels=10)

    def forward(self, crops, features):
        out = torch.zeros(crops.shape[0], NUM_CLASSES)
        out[:, self.k] = 20.0
        return out


def test_the_check_probability_is_of_the_target_and_none_without_a_region():
    labels = np.full((48, 64), -1, np.int16)
    labels[10:30, 20:40] = 3
    rgb, depth = np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 0.1, np.float32)  # 0.95 m
    yes, no = StopCheck(_Sure(3 + 1), SENSOR, 0.5), StopCheck(_Sure(0), SENSOR, 0.5)
    assert yes.probability(rgb, depth, labels, 3, 0.0) == pytest.approx(1.0)
    assert no.probability(rgb, depth, labels, 3, 0.0) == pytest.approx(0.0, abs=1e-6)
    assert yes.probability(rgb, depth, labels, 5, 0.0) is None  # no region of that target
    assert no.agrees(rgb, depth, labels, 5, 0.0) and not no.agrees(rgb, depth, labels, 3, 0.0)
    with pytest.raises(ValueError, match="threshold"):
        StopCheck(_Sure(0), SENSOR, 1.5)
