"""Learned segmentation behind the Perception interface: RGB-D observation -> task-id labels.

The frame is area-averaged by the network's ``input_scale`` (640x480 -> 160x120) and segmented;
the logits are bilinearly upsampled to the frame's resolution divided by ``label_scale``, turned
into probabilities and thresholded there (pixels whose best class probability is below
``threshold`` are unlabelled, as in the paper), and the labels are repeated back to the frame's
resolution.
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from beyond.perception.base import Perception
from beyond.perception.seg_metrics import DEFAULT_THRESHOLD, labels_from_probabilities
from beyond.perception.seg_model import SegmentationNet
from beyond.perception.seg_weights import SHIPPED_WEIGHTS, load_weights

# A wrong STOP ends the episode: the stop decision only trusts pixels this confident, on which the
# mirrored frame agrees (``second_opinion``; on the segmentation val frames the stop rule's
# precision is 0.66 with the 0.55 labels and 0.97 with these; see docs/models/segmentation.md).
DEFAULT_STOP_THRESHOLD = 0.9


def check_frame(rgb, depth, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """Validated (H, W, 3) uint8 RGB and (H, W) float32 depth; errors name the problem."""
    rgb = np.asarray(rgb)
    depth = np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must have shape (H, W, 3), got {rgb.shape}")
    if rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {rgb.dtype}")
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[..., 0]
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth shape {depth.shape} does not match rgb {rgb.shape[:2]}")
    if depth.dtype.kind != "f":
        raise ValueError(f"depth must be a float array (normalised to [0, 1]), got {depth.dtype}")
    if not np.isfinite(depth).all():
        raise ValueError("depth contains NaN or inf")
    h, w = rgb.shape[:2]
    if h % scale or w % scale:
        raise ValueError(f"frame size {w}x{h} must be a multiple of the network's input scale {scale}")
    return rgb, depth.astype(np.float32, copy=False)


def network_input(rgb: np.ndarray, depth: np.ndarray, scale: int, in_channels: int) -> torch.Tensor:
    """(1, C, H/scale, W/scale) float tensor: RGB in [0, 1] (+ depth), area-averaged by ``scale``."""
    x = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().mul_(1.0 / 255.0)
    if in_channels == 4:
        x = torch.cat([x, torch.from_numpy(depth)[None]], 0)
    x = x[None]
    if scale > 1:
        x = F.avg_pool2d(x, scale)
    return x


@lru_cache(maxsize=4)
def cached_weights(path: str) -> SegmentationNet:
    """The model of a weights file, loaded once per process (agents are built per episode; the
    model is only ever run in inference mode, so they can share it)."""
    model, _ = load_weights(path)
    return model


class LearnedPerception(Perception):
    """The shipped segmentation network (or the weights at ``weights``) as a Perception."""

    def __init__(self, weights: str | Path | None = None, threshold: float = DEFAULT_THRESHOLD,
                 device: str = "cpu", model: SegmentationNet | None = None, label_scale: int | None = None,
                 stop_threshold: float = DEFAULT_STOP_THRESHOLD, check_model: SegmentationNet | None = None,
                 stop_check=None):
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"threshold must be in [0, 1], got {threshold}")
        if not threshold <= stop_threshold <= 1.0:
            raise ValueError(f"stop_threshold must be in [threshold, 1], got {stop_threshold}")
        self.stop_threshold = float(stop_threshold)
        self._confidence = None  # the last segment's best class probability (low resolution)
        self._last_input = None  # the last segment's network input and frame size (second_opinion)
        self._mirror_labels = None  # the last segmented frame's mirror-pass stop labels, once computed
        self._last_frame = None  # the last segmented frame: (rgb, depth, stop labels) for check_stop
        self.stop_check = stop_check  # a beyond.perception.stop_check.StopCheck, or None
        if model is None:
            model = cached_weights(str(Path(weights if weights is not None else SHIPPED_WEIGHTS).resolve()))
        self.device = torch.device(device)
        self.model = model.eval().to(self.device).to(memory_format=torch.channels_last)
        self.check_model = None  # a second network asked for its opinion on the stop pixels
        if check_model is not None:
            if check_model.config.input_scale != model.config.input_scale \
                    or check_model.config.in_channels != model.config.in_channels:
                raise ValueError("the check network must read the same input as the main one (input_scale "
                                 f"{check_model.config.input_scale} vs {model.config.input_scale}, in_channels "
                                 f"{check_model.config.in_channels} vs {model.config.in_channels})")
            self.check_model = check_model.eval().to(self.device).to(memory_format=torch.channels_last)
        self._compiled: dict[tuple, torch.jit.ScriptModule] = {}  # per network and input shape (see _forward)
        self.threshold = float(threshold)
        self.scale = model.config.input_scale
        self.label_scale = self.scale if label_scale is None else int(label_scale)
        if self.label_scale < 1 or self.scale % self.label_scale:
            raise ValueError(f"label_scale must divide the network's input scale {self.scale}, got {label_scale}")

    def probabilities(self, rgb, depth, mirrored: bool = False) -> torch.Tensor:
        """(num_classes, H/label_scale, W/label_scale) class probabilities of one frame
        (``mirrored``: of the frame's mirror image, mirrored back)."""
        rgb, depth = check_frame(rgb, depth, self.scale)
        return self._probabilities(self._input(rgb, depth), rgb.shape[:2], mirrored)

    @property
    def check_threshold(self) -> float:
        return 0.0 if self.stop_check is None else self.stop_check.threshold

    def _input(self, rgb, depth) -> torch.Tensor:
        return network_input(rgb, depth, self.scale, self.model.config.in_channels).to(self.device)

    def _probabilities(self, x: torch.Tensor, frame_size, mirrored: bool, model=None) -> torch.Tensor:
        if mirrored:
            x = x.flip(-1)
        with torch.inference_mode():
            logits = self._forward(x.contiguous(memory_format=torch.channels_last), model).float()
            if mirrored:
                logits = logits.flip(-1)
            if self.label_scale != self.scale:
                size = (frame_size[0] // self.label_scale, frame_size[1] // self.label_scale)
                logits = F.interpolate(logits, size=size, mode="bilinear", align_corners=False)
            return torch.softmax(logits[0], dim=0)

    def _forward(self, x: torch.Tensor, model=None) -> torch.Tensor:
        """The logits of ``model`` (default: the main network). A ``SegmentationNet`` runs traced
        and frozen (batch norm folded into the convolutions, convolution and ReLU fused: 15-16
        against 24 ms a frame on one core of an AMD EPYC, the same logits to 2e-5); traced once per
        network and input shape, on first use."""
        model = self.model if model is None else model
        if not isinstance(model, SegmentationNet):
            return model(x)
        key = (id(model), tuple(x.shape), x.dtype, str(x.device))
        net = self._compiled.get(key)
        if net is None:
            with torch.no_grad(), warnings.catch_warnings():
                # torch 2.13 marks TorchScript deprecated; it is still the fastest CPU path for this
                # network here (torch.compile needs a C compiler at run time), and torch is pinned.
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                warnings.simplefilter("ignore", DeprecationWarning)
                net = torch.jit.freeze(torch.jit.trace(model, x.clone()))
            self._compiled[key] = net
        return net(x)

    def _frame_input(self, observations: dict) -> tuple[torch.Tensor, tuple[int, int]]:
        """The observed frame, checked and area-averaged: (network input, frame size)."""
        if "rgb" not in observations or "depth" not in observations:
            raise KeyError("LearnedPerception needs the 'rgb' and 'depth' sensors")
        rgb, depth = check_frame(observations["rgb"], observations["depth"], self.scale)
        return self._input(rgb, depth), rgb.shape[:2]

    def _full_size(self, low: np.ndarray) -> np.ndarray:
        s = self.label_scale
        if s == 1:
            return low
        # Nearest-neighbour back to the frame's resolution: each low-res pixel covers an s x s block.
        return np.repeat(np.repeat(low, s, axis=0), s, axis=1)

    def stop_confidence(self) -> np.ndarray | None:
        """The last ``segment``'s best class probability per pixel, at the frame's resolution."""
        return None if self._confidence is None else self._full_size(self._confidence)

    def labels(self, observations: dict) -> np.ndarray:
        x, size = self._frame_input(observations)
        probs = self._probabilities(x, size, False).cpu().numpy()
        return self._full_size(labels_from_probabilities(probs, self.threshold))

    def segment(self, observations: dict) -> tuple[np.ndarray, np.ndarray]:
        """Map labels at ``threshold`` (the paper's 0.55), and stop labels at ``stop_threshold``
        (one forward pass; the mirror image is read only if ``second_opinion`` asks)."""
        x, size = self._frame_input(observations)
        probs = self._probabilities(x, size, False).cpu().numpy()
        self._last_input, self._mirror_labels = (x, size), None
        self._confidence = probs.max(axis=0)  # at the label resolution; stop_confidence upsamples it
        low = self._full_size(labels_from_probabilities(probs, self.threshold))
        confident = self._full_size(labels_from_probabilities(probs, self.stop_threshold))
        self._last_frame = (observations["rgb"], observations["depth"], confident)
        return low, confident

    def check_stop(self, target: int, pitch: float) -> float | None:
        """The stop check's probability of ``target`` for the last segmented frame's candidate
        region (``beyond.perception.stop_check``), or None without a check."""
        if self.stop_check is None:
            return None
        if self._last_frame is None:
            raise RuntimeError("check_stop() before segment()")
        rgb, depth, confident = self._last_frame
        return self.stop_check.probability(rgb, depth, confident, target, pitch)

    def second_opinion(self, target: int) -> np.ndarray:
        """The pixels of the last segmented frame that its mirror image, segmented and mirrored
        back, also labels ``target`` at ``stop_threshold`` or more, and with a ``check_model``,
        that this second network labels ``target`` too (one or two more forward passes, on the
        steps that ask, and no step of the agent's)."""
        if self._last_input is None:
            raise RuntimeError("second_opinion() before segment()")
        if self._mirror_labels is None:
            x, size = self._last_input
            mirror_probs = self._probabilities(x, size, True).cpu().numpy()
            self._mirror_labels = labels_from_probabilities(mirror_probs, self.stop_threshold)
            if self.check_model is not None:
                check_probs = self._probabilities(x, size, False, self.check_model).cpu().numpy()
                check = labels_from_probabilities(check_probs, self.stop_threshold)
                # Where the two opinions differ the pixel is no evidence: -2 is no task id.
                self._mirror_labels = np.where(check == self._mirror_labels, self._mirror_labels, -2)
        return self._full_size(self._mirror_labels == target)

    def reset(self) -> None:
        self._confidence = self._last_input = self._mirror_labels = self._last_frame = None
