"""A compact encoder-decoder for per-pixel category probabilities (background + 21 goal categories).

Design for accuracy per CPU millisecond (the model card says more):

- the network sees the frame area-averaged by 4 (160x120 for the challenge's 640x480): the
  simulator's objects are large flat-shaded boxes, so little is lost, and every conv costs 16x less;
- RGB *and* depth as input: the agent has the depth sensor anyway, and depth edges separate a
  bed top from the floor in front of it where colours (drawn at random per object) cannot;
- a strided encoder (1/2, 1/4, 1/8, 1/16) of plain 3x3 conv-BN-ReLU blocks with residual blocks
  and dilation at the low resolutions, and an image-level context vector added at 1/16 (the room
  a frame shows says which categories to expect);
- a light decoder with skip connections back to 1/2; logits are bilinearly upsampled to the
  network's input size.

Plain 3x3 convs rather than depthwise-separable ones: at these sizes oneDNN runs dense 3x3 convs
near peak while depthwise ones are memory bound, so they give more accuracy per millisecond here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

from beyond.sim.categories import NUM_CATEGORIES

NUM_CLASSES = NUM_CATEGORIES + 1  # class 0 = background (no goal category), class k+1 = task id k


@dataclass(frozen=True)
class SegModelConfig:
    in_channels: int = 4  # RGB + normalised depth
    widths: tuple[int, int, int, int] = (24, 48, 96, 128)
    decoder_widths: tuple[int, int] = (64, 32)
    num_classes: int = NUM_CLASSES
    input_scale: int = 4  # the frame is area-averaged by this factor before the network

    def __post_init__(self):
        if self.in_channels not in (3, 4):
            raise ValueError(f"in_channels must be 3 (RGB) or 4 (RGB-D), got {self.in_channels}")
        if len(self.widths) != 4 or len(self.decoder_widths) != 2 or min(self.widths + self.decoder_widths) < 1:
            raise ValueError("widths needs 4 and decoder_widths 2 positive entries")
        if self.num_classes < 2 or self.input_scale < 1:
            raise ValueError("num_classes must be >= 2 and input_scale >= 1")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["widths"], d["decoder_widths"] = list(self.widths), list(self.decoder_widths)
        return d

    @staticmethod
    def from_dict(d: dict) -> "SegModelConfig":
        d = dict(d)
        d["widths"], d["decoder_widths"] = tuple(d["widths"]), tuple(d["decoder_widths"])
        return SegModelConfig(**d)


class ConvBNReLU(nn.Sequential):
    def __init__(self, cin: int, cout: int, stride: int = 1, dilation: int = 1, kernel: int = 3):
        pad = dilation * (kernel // 2)
        super().__init__(nn.Conv2d(cin, cout, kernel, stride, pad, dilation=dilation, bias=False),
                         nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class ResidualBlock(nn.Module):
    def __init__(self, channels: int, dilation: int = 1):
        super().__init__()
        self.conv1 = ConvBNReLU(channels, channels, dilation=dilation)
        self.conv2 = nn.Conv2d(channels, channels, 3, 1, dilation, dilation=dilation, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x):
        return F.relu(x + self.bn2(self.conv2(self.conv1(x))))


class SegmentationNet(nn.Module):
    """(B, C, H, W) float input (RGB in [0, 1], depth normalised) -> (B, num_classes, H, W) logits.
    H and W must be multiples of 16."""

    def __init__(self, config: SegModelConfig = SegModelConfig()):
        super().__init__()
        self.config = config
        w1, w2, w3, w4 = config.widths
        d2, d1 = config.decoder_widths
        self.enc1 = ConvBNReLU(config.in_channels, w1, stride=2)
        self.enc2 = nn.Sequential(ConvBNReLU(w1, w2, stride=2), ResidualBlock(w2))
        self.enc3 = nn.Sequential(ConvBNReLU(w2, w3, stride=2), ResidualBlock(w3))
        self.enc4 = nn.Sequential(ConvBNReLU(w3, w4, stride=2), ResidualBlock(w4, dilation=2))
        self.context = nn.Sequential(nn.Conv2d(w4, w4, 1), nn.ReLU(inplace=True))
        self.up3 = ConvBNReLU(w4 + w3, d2)
        self.up2 = ConvBNReLU(d2 + w2, d2)
        self.up1 = ConvBNReLU(d2 + w1, d1)
        self.head = nn.Conv2d(d1, config.num_classes, 1)

    @staticmethod
    def _up_cat(x, skip):
        return torch.cat([F.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False), skip], 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        e1 = self.enc1(x)
        e2 = self.enc2(e1)
        e3 = self.enc3(e2)
        e4 = self.enc4(e3)
        e4 = e4 + self.context(e4.mean(dim=(2, 3), keepdim=True))
        y = self.up3(self._up_cat(e4, e3))
        y = self.up2(self._up_cat(y, e2))
        y = self.up1(self._up_cat(y, e1))
        return F.interpolate(self.head(y), size=size, mode="bilinear", align_corners=False)
