"""The image observation of the paper's image-based baselines, and its ResNet-18 encoder.

The paper (Sec. IV) had no image dataset: it "applied the same rotation augmentation strategy
to the dense point cloud of the clay on the elevated stage (retaining the RGB information),
and converted this cloud back into an image with a fixed camera angle". Here each cloud the
policy is given (after the training's rotation augmentation, normalised as every encoder's
input: conditioning.normalise_clouds) is rendered by ``render_clouds`` to an RGB image from one
fixed orthographic camera (``elevation_deg`` above the horizon, looking along
``azimuth_deg``), nearest point per pixel (a z-buffer), a 3x3 closing of the splats' holes,
and the clay's colour shaded by depth (the simulated clay is one colour, as the real green
clay nearly is; a real image's shading is what tells its shape). The image goes through a
ResNet-18 (He et al. 2016) with GroupNorm instead of BatchNorm and a linear head, as
diffusion policy's vision encoder (Chi et al. 2023), trained from scratch with the policy.
``width`` scales its channels (64: the original's 64-128-256-512).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from sculpt_core.schema import setting

CLAY_RGB = (55 / 255, 150 / 255, 70 / 255)       # the cell's green clay (config/cell.yaml)


@dataclass(frozen=True)
class ImageEncoderConfig:
    size: int = setting(64, minimum=16, description="rendered image side (pixels)")
    width: int = setting(64, minimum=4, description=(
        "channels of ResNet-18's first stage (64: the original's 64-128-256-512)"))
    latent_dim: int = setting(128, minimum=1, description="the encoder's output")
    elevation_deg: float = setting(40.0, minimum=0.0, maximum=90.0, unit="deg",
                                   description="the fixed camera's elevation above horizontal")
    azimuth_deg: float = setting(-90.0, unit="deg", description=(
        "the direction the camera looks along, about z from +x (-90: from +y towards -y)"))
    extent: float = setting(1.0, above=0.0, description=(
        "half the image's side, in normalised cloud units (cloud_scale: 1 = 0.1 m)"))


def camera_axes(cfg: ImageEncoderConfig) -> torch.Tensor:
    """(3, 3) rows: image right, image up, forward (depth) in the cloud's frame."""
    e, a = math.radians(cfg.elevation_deg), math.radians(cfg.azimuth_deg)
    forward = torch.tensor([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), -math.sin(e)])
    right = torch.tensor([math.sin(a), -math.cos(a), 0.0])     # horizontal, also from above
    up = torch.linalg.cross(right, forward)
    return torch.stack([right, up, forward])


@torch.no_grad()
def render_clouds(points: torch.Tensor, cfg: ImageEncoderConfig) -> torch.Tensor:
    """(B, N, 3) normalised clouds -> (B, 3, S, S) RGB images in [0, 1] (background 0)."""
    b, n, _ = points.shape
    s = cfg.size
    view = points.float() @ camera_axes(cfg).to(points.device).T       # right, up, depth
    col = ((view[..., 0] + cfg.extent) / (2 * cfg.extent) * s).floor().long()
    row = ((cfg.extent - view[..., 1]) / (2 * cfg.extent) * s).floor().long()
    near = (1 - (view[..., 2] + cfg.extent) / (2 * cfg.extent)).clamp(0.02, 1.0)
    inside = (col >= 0) & (col < s) & (row >= 0) & (row < s)
    batch = torch.arange(b, device=points.device)[:, None].expand(b, n)
    flat = (batch * s * s + row * s + col)[inside]
    closeness = torch.zeros(b * s * s, device=points.device)
    closeness.scatter_reduce_(0, flat, near[inside], reduce="amax")
    closeness = closeness.view(b, 1, s, s)
    # close the splats' holes: a pixel no point hit takes its nearest neighbour's value
    closeness = torch.where(closeness > 0, closeness,
                            nn.functional.max_pool2d(closeness, 3, 1, 1))
    shade = torch.where(closeness > 0, 0.2 + 0.8 * ((closeness - 0.2) / 0.6).clamp(0, 1),
                        torch.zeros_like(closeness))
    return shade * torch.tensor(CLAY_RGB, device=points.device).view(1, 3, 1, 1)


def _norm(channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, channels // 16), channels)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.norm1 = _norm(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.norm2 = _norm(cout)
        self.shortcut = nn.Identity() if stride == 1 and cin == cout else nn.Sequential(
            nn.Conv2d(cin, cout, 1, stride, bias=False), _norm(cout))

    def forward(self, x):
        y = torch.relu(self.norm1(self.conv1(x)))
        return torch.relu(self.norm2(self.conv2(y)) + self.shortcut(x))


class ResNet18(nn.Module):
    """ResNet-18's layout (a 7x7 stem, 4 stages of 2 basic blocks), GroupNorm, avg-pooled."""

    def __init__(self, width: int, out_dim: int):
        super().__init__()
        self.stem = nn.Sequential(nn.Conv2d(3, width, 7, 2, 3, bias=False), _norm(width),
                                  nn.ReLU(inplace=True), nn.MaxPool2d(3, 2, 1))
        stages, cin = [], width
        for i, cout in enumerate(width * m for m in (1, 2, 4, 8)):
            stages += [BasicBlock(cin, cout, 1 if i == 0 else 2), BasicBlock(cout, cout, 1)]
            cin = cout
        self.stages = nn.Sequential(*stages)
        self.head = nn.Linear(cin, out_dim)

    def forward(self, images):
        return self.head(self.stages(self.stem(images)).mean(dim=(2, 3)))


class ImageEncoder(nn.Module):
    """(B, N, 3) normalised clouds -> their images -> (B, latent_dim); PointBERT's interface."""

    def __init__(self, cfg: ImageEncoderConfig):
        super().__init__()
        self.cfg = cfg
        self.net = ResNet18(cfg.width, cfg.latent_dim)

    def forward(self, points):
        return self.net(render_clouds(points, self.cfg))
