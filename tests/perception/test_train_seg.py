import json

import numpy as np
import pytest
import torch

from beyond.perception.seg_data import SegDataConfig, generate_seg_data
from beyond.perception.seg_model import SegModelConfig
from beyond.perception.seg_weights import load_weights
from beyond.perception.train_seg import TrainSegConfig, class_weights, lr_at, train_segmentation
from beyond.sim.config import SensorConfig

TINY = SegModelConfig(widths=(8, 16, 16, 16), decoder_widths=(16, 8), input_scale=2)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("segdata")
    cfg = SegDataConfig(split="train", num_scenes=2, frames_per_scene=16, scenes_per_shard=1,
                        sensor=SensorConfig(width=128, height=96))
    return str(generate_seg_data(cfg, d, progress=False))


def _config(data_dir, **kw):
    base = dict(train_data=data_dir, val_data=data_dir, steps=24, batch_size=4, lr=0.01, warmup_steps=2,
                eval_every=12, checkpoint_every=6, val_frames=8, model=TINY)
    base.update(kw)
    return TrainSegConfig(**base)


def test_short_training_lowers_the_loss(data_dir, tmp_path, one_torch_thread):
    cfg = _config(data_dir, steps=60, eval_every=60, checkpoint_every=60)
    train_segmentation(cfg, tmp_path, device="cpu", progress=False)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    losses = [e.value for e in acc.Scalars("train/loss")]
    assert len(losses) == 3  # every 20 steps
    assert losses[-1] < 0.8 * losses[0]
    assert "val/miou" in acc.Tags()["scalars"]
    model, card = load_weights(tmp_path / "model.pt")
    assert card["steps"] == 60 and 0.0 <= card["miou"] <= 1.0
    lines = [json.loads(s) for s in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["step"] == 60


def test_resume_continues_exactly(data_dir, tmp_path, one_torch_thread):
    cfg = _config(data_dir)
    train_segmentation(cfg, tmp_path / "straight", device="cpu", progress=False)
    r = train_segmentation(cfg, tmp_path / "resumed", device="cpu", progress=False, stop_after=10)
    assert r["step"] == 10 and not r["finished"] and not (tmp_path / "resumed" / "model.pt").exists()
    train_segmentation(cfg, tmp_path / "resumed", device="cpu", progress=False)
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)
    assert a["step"] == b["step"] == 24
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    # A different config does not silently resume someone else's run.
    with pytest.raises(ValueError, match="another config"):
        train_segmentation(_config(data_dir, lr=0.02), tmp_path / "resumed", device="cpu", progress=False)


def test_corrupt_checkpoint_is_an_error(data_dir, tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt"):
        train_segmentation(_config(data_dir), tmp_path, device="cpu", progress=False)


def test_learning_rate_schedule():
    cfg = TrainSegConfig(steps=100, warmup_steps=10, lr=1.0)
    assert lr_at(0, cfg) == pytest.approx(0.1)
    assert lr_at(9, cfg) == pytest.approx(1.0)
    assert lr_at(10, cfg) == pytest.approx(1.0)
    assert lr_at(55, cfg) == pytest.approx(0.5)
    assert lr_at(100, cfg) == pytest.approx(0.0, abs=1e-12)


def test_class_weights_favour_rare_classes():
    labels = np.array([-1] * 90 + [0] * 9 + [1] * 1)
    w = class_weights(labels, 4, power=0.5, cap=5.0)
    assert w[0] == 1.0 and w[1] == pytest.approx(np.sqrt(90 / 9))
    assert w[2] == pytest.approx(5.0)  # sqrt(90) = 9.5, capped
    assert w[3] == 1.0  # absent


def test_cuda_without_a_gpu_is_a_clear_error(data_dir, tmp_path):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    with pytest.raises(ValueError, match="no CUDA"):
        train_segmentation(_config(data_dir), tmp_path, device="cuda", progress=False)


def test_hard_frames_fill_their_share_of_every_batch(data_dir, tmp_path, one_torch_thread, monkeypatch):
    import beyond.perception.train_seg as train_seg

    hard_dir = tmp_path / "hard"
    generate_seg_data(SegDataConfig(split="train", num_scenes=1, first_scene=5, frames_per_scene=6,
                                    sensor=SensorConfig(width=128, height=96)), hard_dir, progress=False)
    sizes = []
    original = train_seg.make_batch

    def recording(data, idx, flip, in_channels, device):
        sizes.append((len(data["labels"]), len(idx)))
        return original(data, idx, flip, in_channels, device)

    monkeypatch.setattr(train_seg, "make_batch", recording)
    cfg = _config(data_dir, steps=4, eval_every=100, checkpoint_every=100, val_frames=0, batch_size=8,
                  hard_data=str(hard_dir), hard_fraction=0.25)
    train_segmentation(cfg, tmp_path / "run", device="cpu", progress=False)
    assert sizes == [(32, 6), (6, 2)] * 4  # 32 train frames, 6 hard ones: 6 + 2 a batch
    _, card = load_weights(tmp_path / "run" / "model.pt")
    assert card["hard_frames"] == 6
    with pytest.raises(ValueError, match="hard_fraction"):
        _config(data_dir, hard_fraction=1.0)


def test_the_far_pixel_weight_is_a_weighted_mean_that_reduces_to_the_plain_loss():
    import torch
    from torch.nn import functional as F

    from beyond.perception.train_seg import segmentation_loss

    g = torch.Generator().manual_seed(0)
    logits = torch.randn(2, 4, 3, 5, generator=g)
    y = torch.randint(0, 4, (2, 3, 5), generator=g)
    w = torch.tensor([1.0, 2.0, 0.5, 3.0])
    depth = torch.rand(2, 3, 5, generator=g)
    plain = F.cross_entropy(logits, y, weight=w)
    assert torch.allclose(segmentation_loss(logits, y, w), plain)
    assert torch.allclose(segmentation_loss(logits, y, w, depth, 0.5, 1.0), plain)
    # by hand: per-pixel losses weighted w[y] * (far goal pixel ? 4 : 1)
    per = F.cross_entropy(logits, y, reduction="none")
    k = w[y] * torch.where((depth >= 0.5) & (y > 0), 4.0, 1.0)
    assert torch.allclose(segmentation_loss(logits, y, w, depth, 0.5, 4.0), (per * k).sum() / k.sum())
    assert not torch.allclose(segmentation_loss(logits, y, w, depth, 0.5, 4.0), plain)
