import numpy as np
import pytest
import torch

from beyond.perception.learned import LearnedPerception
from beyond.perception.seg_data import SegDataConfig, render_scene_frames
from beyond.perception.seg_metrics import confusion_matrix, mean_iou
from beyond.perception.seg_model import NUM_CLASSES, SegmentationNet, SegModelConfig
from beyond.perception.seg_weights import SHIPPED_WEIGHTS, WEIGHTS_FORMAT, load_weights, save_weights


def _tiny(**kw):
    return SegmentationNet(SegModelConfig(widths=(4, 8, 8, 8), decoder_widths=(8, 4), **kw))


def test_round_trip_keeps_the_predictions(tmp_path):
    torch.manual_seed(0)
    model = _tiny().eval()
    save_weights(model, tmp_path / "w.pt", card={"miou": 0.5})
    loaded, card = load_weights(tmp_path / "w.pt")
    assert card == {"miou": 0.5}
    x = torch.rand(1, 4, 32, 48)
    with torch.no_grad():
        # weights are stored as float16: the logits agree to that precision
        np.testing.assert_allclose(model(x).numpy(), loaded(x).numpy(), atol=2e-2)


def test_another_architecture_is_an_error(tmp_path):
    save_weights(_tiny(), tmp_path / "w.pt")
    obj = torch.load(tmp_path / "w.pt", weights_only=True)
    obj["model_config"]["widths"] = [4, 8, 8, 16]  # the tensors no longer fit
    torch.save(obj, tmp_path / "shape.pt")
    with pytest.raises(ValueError, match="shape"):
        load_weights(tmp_path / "shape.pt")
    obj = torch.load(tmp_path / "w.pt", weights_only=True)
    del obj["state_dict"]["head.bias"]
    torch.save(obj, tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="missing.*head.bias"):
        load_weights(tmp_path / "missing.pt")
    obj = torch.load(tmp_path / "w.pt", weights_only=True)
    obj["state_dict"]["extra.weight"] = torch.zeros(3)
    torch.save(obj, tmp_path / "extra.pt")
    with pytest.raises(ValueError, match="unexpected.*extra.weight"):
        load_weights(tmp_path / "extra.pt")
    obj = torch.load(tmp_path / "w.pt", weights_only=True)
    obj["model_config"]["depth_of_field"] = 3
    torch.save(obj, tmp_path / "arch.pt")
    with pytest.raises(ValueError, match="another architecture"):
        load_weights(tmp_path / "arch.pt")


def test_another_class_count_is_an_error(tmp_path):
    save_weights(_tiny(num_classes=NUM_CLASSES + 1), tmp_path / "w.pt")
    with pytest.raises(ValueError, match="classes"):
        load_weights(tmp_path / "w.pt")


def test_corrupt_and_foreign_files_are_errors(tmp_path):
    save_weights(_tiny(), tmp_path / "w.pt")
    data = (tmp_path / "w.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="corrupt"):
        load_weights(tmp_path / "cut.pt")
    torch.save({"format": "something", "state_dict": {}}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="format"):
        load_weights(tmp_path / "other.pt")
    with pytest.raises(FileNotFoundError):
        load_weights(tmp_path / "nope.pt")
    obj = torch.load(tmp_path / "w.pt", weights_only=True)
    obj["state_dict"]["head.bias"][0] = float("nan")
    torch.save(obj, tmp_path / "nan.pt")
    with pytest.raises(ValueError, match="NaN"):
        load_weights(tmp_path / "nan.pt")
    assert WEIGHTS_FORMAT in str(torch.load(tmp_path / "w.pt", weights_only=True)["format"])


def test_the_shipped_weights_load_strictly():
    assert SHIPPED_WEIGHTS.is_file(), "the package must ship its segmentation weights"
    assert SHIPPED_WEIGHTS.stat().st_size < 5_000_000
    model, _ = load_weights()
    assert model.config.num_classes == NUM_CLASSES


# A fixed set of 60 frames (3 in each of the 20 val apartments the model card's figures come
# from, seeds 1,000,000-1,000,019; val scenes are never trained on), rendered at the challenge's
# 640x480 at test time, deterministically in (config seed, scene seed).
FIXED_VAL_FRAMES = SegDataConfig(split="val", num_scenes=20, frames_per_scene=3, scenes_per_shard=20)
# Measured on this set with the shipped weights (torch 2.13 CPU): mIoU 0.769 over the 20
# categories present, pixel accuracy 0.960 (docs/models/segmentation.md: 0.681 and 0.948 on 600
# frames). The floors are ~0.1 below what was measured and under the card's figures, far above
# chance: labelling everything background gives mIoU 0 and pixel accuracy 0.79 on this set, a
# randomly initialised network mIoU 0.006.
MIOU_FLOOR = 0.65
PIXEL_ACCURACY_FLOOR = 0.9


def test_the_shipped_model_segments_val_frames(one_torch_thread):
    """mIoU of the shipped model, as the agent gets its labels (LearnedPerception.labels at the
    0.55 threshold, 640x480) on frames rendered now, not the figure stored in the weights file."""
    perception = LearnedPerception()  # the shipped weights
    conf = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    for seed in FIXED_VAL_FRAMES.seeds:
        frames = render_scene_frames(seed, FIXED_VAL_FRAMES)
        assert frames["rgb"].shape[1:] == (480, 640, 3)
        for rgb, depth, labels in zip(frames["rgb"], frames["depth"], frames["labels"]):
            pred = perception.labels({"rgb": rgb, "depth": depth.astype(np.float32)[..., None]})
            assert pred.shape == labels.shape
            conf += confusion_matrix(pred.astype(np.int64) + 1, labels.astype(np.int64) + 1, NUM_CLASSES)
    assert conf.sum() == 60 * 640 * 480
    present = int((conf[1:].sum(axis=1) > 0).sum())
    assert present >= 15, f"only {present} categories in the fixed frames"  # 20 when measured
    miou = mean_iou(conf)
    pixel_accuracy = float(np.trace(conf) / conf.sum())
    assert miou >= MIOU_FLOOR, f"mIoU {miou:.3f} on the fixed val frames (measured 0.769)"
    assert pixel_accuracy >= PIXEL_ACCURACY_FLOOR, f"pixel accuracy {pixel_accuracy:.3f} (measured 0.960)"


def test_perception_checks_its_input():
    p = LearnedPerception(model=_tiny())
    rgb = np.zeros((48, 64, 3), np.uint8)
    depth = np.zeros((48, 64, 1), np.float32)
    assert p.labels({"rgb": rgb, "depth": depth}).shape == (48, 64)
    with pytest.raises(ValueError, match="uint8"):
        p.labels({"rgb": rgb.astype(np.float32), "depth": depth})
    with pytest.raises(ValueError, match="shape"):
        p.labels({"rgb": rgb[..., :2], "depth": depth})
    with pytest.raises(ValueError, match="does not match"):
        p.labels({"rgb": rgb, "depth": depth[:40]})
    with pytest.raises(ValueError, match="multiple"):
        p.labels({"rgb": rgb[:46], "depth": depth[:46]})
    bad = depth.copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        p.labels({"rgb": rgb, "depth": bad})
    with pytest.raises(KeyError, match="rgb"):
        p.labels({"depth": depth})


def test_perception_applies_the_threshold_per_pixel():
    """A model whose logits favour class 1 (task 0) everywhere: confident pixels keep the label,
    and raising the threshold above its probability unlabels every pixel."""
    model = _tiny().eval()
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        model.head.bias[1] = 3.0  # softmax: p(class 1) = e^3 / (e^3 + 21)
    p1 = float(np.exp(3.0) / (np.exp(3.0) + NUM_CLASSES - 1))
    obs = {"rgb": np.zeros((48, 64, 3), np.uint8), "depth": np.zeros((48, 64, 1), np.float32)}
    assert (LearnedPerception(model=model, threshold=p1 - 0.01).labels(obs) == 0).all()
    assert (LearnedPerception(model=model, threshold=p1 + 0.01).labels(obs) == -1).all()


def _favouring_class_1():
    """A tiny model whose output is class 1 (task 0) everywhere, and that class's probability."""
    model = _tiny().eval()
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
        model.head.bias[1] = 5.0
    return model, float(np.exp(5.0) / (np.exp(5.0) + NUM_CLASSES - 1))


def test_stop_labels_need_confidence_and_the_second_opinion_is_the_mirror_image():
    """Stop labels need the stop threshold; the second opinion (the mirrored frame) is read only
    when asked: a model that labels the brighter half of the image class 1 (task 0) and the other
    half class 2 sees task 1 everywhere in the mirror, so it confirms no task-0 pixel."""
    model, p1 = _favouring_class_1()
    obs = {"rgb": np.zeros((48, 64, 3), np.uint8), "depth": np.zeros((48, 64, 1), np.float32)}
    # Uniform output: mirror and frame agree; the stop threshold decides.
    low, stop = LearnedPerception(model=model, threshold=0.5, stop_threshold=p1 - 0.01).segment(obs)
    assert (low == 0).all() and (stop == 0).all()
    low, stop = LearnedPerception(model=model, threshold=0.5, stop_threshold=p1 + 0.01).segment(obs)
    assert (low == 0).all() and (stop == -1).all()

    class HalfImage(torch.nn.Module):  # class 1 left of the centre, class 2 right of it
        config = model.config

        def forward(self, x):
            out = torch.zeros(x.shape[0], NUM_CLASSES, *x.shape[-2:])
            w = x.shape[-1]
            brighter_left = (x[:, 0, :, : w // 2].mean() > x[:, 0, :, w // 2:].mean()).item()
            out[:, 1 if brighter_left else 2] = 10.0
            return out

    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[:, :32] = 255  # the left half is bright: class 1 everywhere, but class 2 in the mirror
    calls = []
    half = HalfImage()
    half.register_forward_hook(lambda *a: calls.append(1))
    perception = LearnedPerception(model=half, threshold=0.5, stop_threshold=0.9)
    with pytest.raises(RuntimeError, match="segment"):
        perception.second_opinion(0)
    low, stop = perception.segment({"rgb": rgb, "depth": obs["depth"]})
    assert (low == 0).all() and (stop == 0).all() and len(calls) == 1  # one pass per frame
    assert not perception.second_opinion(0).any() and perception.second_opinion(1).all()
    assert len(calls) == 2  # the mirror pass, once per frame however often it is asked
    perception.segment({"rgb": rgb, "depth": obs["depth"]})
    perception.second_opinion(0)
    assert len(calls) == 4
    with pytest.raises(ValueError, match="stop_threshold"):
        LearnedPerception(model=model, threshold=0.6, stop_threshold=0.5)


def test_a_check_network_must_agree_with_the_mirror_before_a_pixel_is_stop_evidence():
    """With ``check_model``, a pixel confirms the target only where the mirror image and the second
    network both label it so: the same network as a check changes nothing, a network that sees
    another class vetoes every pixel, and it runs only when the second opinion is asked for."""
    model, p1 = _favouring_class_1()
    obs = {"rgb": np.zeros((48, 64, 3), np.uint8), "depth": np.zeros((48, 64, 1), np.float32)}
    same = LearnedPerception(model=model, threshold=0.5, stop_threshold=p1 - 0.01, check_model=model)
    same.segment(obs)
    assert same.second_opinion(0).all() and not same.second_opinion(1).any()

    other = _tiny().eval()  # class 2 (task 1) everywhere
    with torch.no_grad():
        for p in other.parameters():
            p.zero_()
        other.head.bias[2] = 5.0
    calls = []
    other.register_forward_hook(lambda *a: calls.append(1))
    vetoed = LearnedPerception(model=model, threshold=0.5, stop_threshold=p1 - 0.01, check_model=other)
    low, stop = vetoed.segment(obs)
    assert (stop == 0).all() and calls == []  # the frame's own labels are the main network's alone
    assert not vetoed.second_opinion(0).any() and not vetoed.second_opinion(1).any()
    assert calls  # run (traced) once asked
    wide = SegmentationNet(SegModelConfig(in_channels=3, widths=(4, 4, 4, 4), decoder_widths=(4, 4), input_scale=1))
    with pytest.raises(ValueError, match="same input"):
        LearnedPerception(model=model, check_model=wide)


def test_the_stop_confidence_is_the_best_class_probability_at_frame_size():
    model, p1 = _favouring_class_1()
    perception = LearnedPerception(model=model, threshold=0.5, stop_threshold=0.9)
    assert perception.stop_confidence() is None  # before any frame
    obs = {"rgb": np.zeros((48, 64, 3), np.uint8), "depth": np.zeros((48, 64, 1), np.float32)}
    perception.segment(obs)
    confidence = perception.stop_confidence()
    assert confidence.shape == (48, 64) and np.allclose(confidence, p1, atol=1e-5)


def test_the_traced_network_gives_the_eager_logits_for_every_input_shape(one_torch_thread):
    torch.manual_seed(0)
    model = SegmentationNet(SegModelConfig(widths=(8, 8, 16, 16), decoder_widths=(8, 8)))
    for bn in (m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)):
        bn.running_mean.uniform_(-0.5, 0.5)  # batch-norm statistics that folding must carry over
        bn.running_var.uniform_(0.5, 2.0)
    perception = LearnedPerception(model=model)
    for shape in ((1, 4, 48, 64), (1, 4, 32, 32), (1, 4, 48, 64)):
        x = torch.rand(shape).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            eager = model(x)
            traced = perception._forward(x)
        assert traced.shape == eager.shape and torch.allclose(traced, eager, atol=1e-4)
    assert len(perception._compiled) == 2  # one trace per shape
