"""A small image encoder for visuomotor policies: ResNet-style CNN, GroupNorm, spatial softmax.

One encoder per camera. The reference uses a ResNet-18 with its BatchNorm swapped for GroupNorm
(BatchNorm's running statistics interact badly with the EMA weights used at evaluation). This one
is much smaller, so it trains in minutes on a CPU, and is written here so that torchvision is not
needed. Images go in as uint8 and come out as one feature vector::

    image (B, H, W, 3) uint8  ->  crop (training: random; eval: centre) to (B, 3, c, c) in [-1, 1]
      -> stem conv 3x3 stride 2 -> residual stages (GroupNorm, ReLU), stride 2 between stages
      -> (B, C, h, w) -> spatial softmax: K keypoints (x, y) -> (B, 2K) -> Linear -> (B, feature_dim)

Spatial softmax (Levine et al. 2016) turns each of K feature maps into the expected image position
of its activation, which keeps *where* things are: what a manipulation policy needs.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["ImageEncoder", "SpatialSoftmax", "expected_keypoints", "crop"]


def crop(images: torch.Tensor, size: int, random: bool, generator: torch.Generator | None = None) -> torch.Tensor:
    """Crop (B, C, H, W) to (B, C, size, size): one random offset per image, or the centre."""
    b, _, h, w = images.shape
    if size > min(h, w):
        raise ValueError(f"crop size {size} is larger than the image ({h}x{w})")
    if size == h == w:
        return images
    if not random:
        top, left = (h - size) // 2, (w - size) // 2
        return images[:, :, top:top + size, left:left + size]
    tops = torch.randint(0, h - size + 1, (b,), generator=generator).tolist()
    lefts = torch.randint(0, w - size + 1, (b,), generator=generator).tolist()
    return torch.stack([im[:, t:t + size, l:l + size] for im, t, l in zip(images, tops, lefts)])


class SpatialSoftmax(nn.Module):
    """(B, C, h, w) feature maps -> (B, 2K) expected keypoint coordinates in [-1, 1]."""

    def __init__(self, in_channels: int, num_keypoints: int):
        super().__init__()
        self.proj = nn.Conv2d(in_channels, num_keypoints, 1)
        self.num_keypoints = num_keypoints

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return expected_keypoints(self.proj(x))


def expected_keypoints(x: torch.Tensor) -> torch.Tensor:
    """(B, K, h, w) keypoint maps -> (B, 2K): each map's softmax over its pixels, and the expected
    (x, y) in [-1, 1] under it."""
    b, k, h, w = x.shape
    attn = F.softmax(x.reshape(b, k, h * w), dim=-1)
    ys = torch.linspace(-1, 1, h, device=x.device, dtype=x.dtype)
    xs = torch.linspace(-1, 1, w, device=x.device, dtype=x.dtype)
    grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
    ex = (attn * grid_x.reshape(1, 1, -1)).sum(-1)
    ey = (attn * grid_y.reshape(1, 1, -1)).sum(-1)
    return torch.stack([ex, ey], dim=-1).reshape(b, 2 * k)


class _ResBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, groups: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(groups, cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(groups, cout)
        self.skip = (nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.GroupNorm(groups, cout))
                     if stride != 1 or cin != cout else nn.Identity())

    def forward(self, x):
        y = F.relu(self.norm1(self.conv1(x)))
        y = self.norm2(self.conv2(y))
        return F.relu(y + self.skip(x))


class ImageEncoder(nn.Module):
    """uint8 images (B, H, W, 3) -> features (B, feature_dim). See the module docstring.

    Args:
        crop_size: side of the square crop (random in training, centre in eval).
        channels: channels of the stem and of each residual stage.
        num_keypoints: K for the spatial softmax.
        feature_dim: output size.
        groups: GroupNorm groups (must divide every channel count).
    """

    def __init__(self, crop_size: int = 76, channels: Sequence[int] = (16, 32, 64), num_keypoints: int = 32,
                 feature_dim: int = 64, groups: int = 8):
        super().__init__()
        for c in channels:
            if c % groups:
                raise ValueError(f"ImageEncoder: {c} channels are not divisible by groups={groups}")
        self.crop_size = crop_size
        self.stem = nn.Sequential(nn.Conv2d(3, channels[0], 3, 2, 1, bias=False), nn.GroupNorm(groups, channels[0]),
                                  nn.ReLU())
        stages = []
        for i, c in enumerate(channels):
            cin = channels[max(0, i - 1)]
            stages.append(_ResBlock(cin, c, 1 if i == 0 else 2, groups))
        self.stages = nn.Sequential(*stages)
        self.keypoints = SpatialSoftmax(channels[-1], num_keypoints)
        self.out = nn.Linear(2 * num_keypoints, feature_dim)
        self.feature_dim = feature_dim

    def forward(self, images: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"ImageEncoder wants (B, H, W, 3) images, got {tuple(images.shape)}")
        x = images.permute(0, 3, 1, 2).float() / 127.5 - 1.0   # (B, 3, H, W) in [-1, 1]
        x = crop(x, self.crop_size, random=self.training, generator=generator)
        return self.out(self.keypoints(self.stages(self.stem(x))))
