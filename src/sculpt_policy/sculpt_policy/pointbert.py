"""PointBERT-style point transformer encoder (Yu et al. 2022), as SculptDiff uses it.

Tokeniser: farthest-point sampling of G centres, kNN groups of K points relative to their
centre, a mini-PointNet per group -> token. A cls token and a learned positional embedding of
the centres, then a transformer encoder. Output: concat(cls, max over group tokens) -> MLP
projection head (GELU) -> latent (512 in the paper preset).

Module names follow the official Point-BERT code (``cls_token``, ``cls_pos``, ``encoder``,
``reduce_dim``, ``pos_embed``, ``blocks.blocks.N.{norm1,attn.qkv,attn.proj,norm2,mlp.fc1,
mlp.fc2}``, ``norm``) so its checkpoints load by name (see ``load_pointbert_checkpoint``).
FPS and kNN are plain torch: they run on CPU and GPU.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from sculpt_core.schema import IntList, setting


@dataclass(frozen=True)
class EncoderConfig:
    num_group: int = setting(64, minimum=1, description="G: groups (FPS centres)")
    group_size: int = setting(32, minimum=1, description="K: points per group (kNN)")
    encoder_dims: int = setting(256, minimum=1, description="mini-PointNet output")
    pointnet_dims: IntList = setting(default_factory=lambda: [128, 256, 512],
                                     description="mini-PointNet layers (Point-BERT's)")
    trans_dim: int = setting(384, minimum=1, description="transformer width")
    depth: int = setting(12, minimum=1, description="transformer blocks")
    num_heads: int = setting(6, minimum=1, description="attention heads")
    head_dims: IntList = setting(default_factory=lambda: [1024, 512, 512], description=(
        "projection head, from 2 x trans_dim; the last is the latent"))
    drop_path: float = setting(0.1, minimum=0.0, maximum=1.0, description="stochastic depth")

    @property
    def latent_dim(self) -> int:
        return self.head_dims[-1]


def farthest_point_sample(xyz: torch.Tensor, n: int, start: torch.Tensor | None = None
                          ) -> torch.Tensor:
    """(B, N, 3) -> (B, n) indices. Deterministic start at index 0 unless ``start`` (B,) given."""
    b, npts, _ = xyz.shape
    idx = torch.zeros(b, n, dtype=torch.long, device=xyz.device)
    dist = torch.full((b, npts), float("inf"), device=xyz.device, dtype=xyz.dtype)
    far = start if start is not None else torch.zeros(b, dtype=torch.long, device=xyz.device)
    batch = torch.arange(b, device=xyz.device)
    for i in range(n):
        idx[:, i] = far
        centre = xyz[batch, far].unsqueeze(1)
        dist = torch.minimum(dist, ((xyz - centre) ** 2).sum(-1))
        far = dist.argmax(-1)
    return idx


def group_points(xyz: torch.Tensor, num_group: int, group_size: int):
    """(B, N, 3) -> neighbourhoods (B, G, K, 3) relative to centres, and centres (B, G, 3)."""
    with torch.no_grad():
        centre_idx = farthest_point_sample(xyz, num_group)
        batch = torch.arange(xyz.shape[0], device=xyz.device)[:, None]
        centres = xyz[batch, centre_idx]
        knn = torch.cdist(centres, xyz).topk(group_size, dim=-1, largest=False).indices
    neighbourhood = xyz[batch[:, :, None], knn] - centres.unsqueeze(2)
    return neighbourhood, centres


class Encoder(nn.Module):
    """Mini-PointNet over each group (Point-BERT's ``Encoder``)."""

    def __init__(self, encoder_channel: int, dims=(128, 256, 512)):
        super().__init__()
        d0, d1, d2 = dims
        self.first_conv = nn.Sequential(nn.Conv1d(3, d0, 1), nn.BatchNorm1d(d0),
                                        nn.ReLU(inplace=True), nn.Conv1d(d0, d1, 1))
        self.second_conv = nn.Sequential(nn.Conv1d(2 * d1, d2, 1), nn.BatchNorm1d(d2),
                                         nn.ReLU(inplace=True),
                                         nn.Conv1d(d2, encoder_channel, 1))
        self.encoder_channel = encoder_channel

    @staticmethod
    def _pointwise(seq: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
        """Apply conv(1x1) - BN - ReLU - conv(1x1) to (M, C) rows: the 1x1 convolutions as
        matrix products (5-10x faster on CPU than Conv1d over short groups), same weights."""
        conv1, bn, relu, conv2 = seq
        x = nn.functional.linear(x, conv1.weight.squeeze(-1), conv1.bias)
        x = relu(bn(x))
        return nn.functional.linear(x, conv2.weight.squeeze(-1), conv2.bias)

    def forward(self, groups: torch.Tensor) -> torch.Tensor:
        b, g, k, _ = groups.shape
        feat = self._pointwise(self.first_conv, groups.reshape(b * g * k, 3))
        feat = feat.reshape(b * g, k, -1)
        glob = feat.max(dim=1, keepdim=True).values
        feat = torch.cat([glob.expand(-1, k, -1), feat], dim=2).reshape(b * g * k, -1)
        feat = self._pointwise(self.second_conv, feat).reshape(b * g, k, -1)
        return feat.max(dim=1).values.reshape(b, g, self.encoder_channel)


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1, self.act, self.fc2 = nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class Attention(nn.Module):
    def __init__(self, dim: int, num_heads: int):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, dim * 3, bias=False)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.num_heads, c // self.num_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)
        out = nn.functional.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, n, c))


class Block(nn.Module):
    def __init__(self, dim: int, num_heads: int, drop_path: float):
        super().__init__()
        self.norm1, self.attn = nn.LayerNorm(dim), Attention(dim, num_heads)
        self.norm2, self.mlp = nn.LayerNorm(dim), Mlp(dim, dim * 4)
        self.drop_path = drop_path

    def _drop(self, x):
        if not self.training or self.drop_path == 0:
            return x
        keep = (torch.rand(x.shape[0], 1, 1, device=x.device) >= self.drop_path).to(x.dtype)
        return x * keep / (1 - self.drop_path)

    def forward(self, x, pos):
        x = x + pos
        x = x + self._drop(self.attn(self.norm1(x)))
        return x + self._drop(self.mlp(self.norm2(x)))


class TransformerEncoder(nn.Module):
    def __init__(self, dim, depth, num_heads, drop_path):
        super().__init__()
        rates = [drop_path * i / max(depth - 1, 1) for i in range(depth)]
        self.blocks = nn.ModuleList([Block(dim, num_heads, r) for r in rates])

    def forward(self, x, pos):
        for block in self.blocks:
            x = block(x, pos)
        return x


class PointBERT(nn.Module):
    """(B, N, 3) normalised clouds -> (B, latent_dim)."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.trans_dim
        self.encoder = Encoder(cfg.encoder_dims, cfg.pointnet_dims)
        self.reduce_dim = nn.Linear(cfg.encoder_dims, d)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, d))
        self.cls_pos = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.pos_embed = nn.Sequential(nn.Linear(3, 128), nn.GELU(), nn.Linear(128, d))
        self.blocks = TransformerEncoder(d, cfg.depth, cfg.num_heads, cfg.drop_path)
        self.norm = nn.LayerNorm(d)
        layers, width = [], 2 * d
        for i, out in enumerate(cfg.head_dims):
            layers.append(nn.Linear(width, out))
            if i < len(cfg.head_dims) - 1:
                layers.append(nn.GELU())
            width = out
        self.head = nn.Sequential(*layers)

    def forward(self, xyz: torch.Tensor) -> torch.Tensor:
        groups, centres = group_points(xyz, self.cfg.num_group, self.cfg.group_size)
        tokens = self.reduce_dim(self.encoder(groups))
        b = tokens.shape[0]
        x = torch.cat([self.cls_token.expand(b, -1, -1), tokens], dim=1)
        pos = torch.cat([self.cls_pos.expand(b, -1, -1), self.pos_embed(centres)], dim=1)
        x = self.norm(self.blocks(x, pos))
        feature = torch.cat([x[:, 0], x[:, 1:].max(dim=1).values], dim=-1)
        return self.head(feature)


# Pretraining heads of the official Point_BERT/MaskTransformer that our encoder does not have;
# the official PointTransformer.load_model_from_ckpt skips transformer_q.cls_head the same way.
_OFFICIAL_SKIPPED = ("cls_head",)


def map_pointbert_keys(state_dict: dict) -> tuple[dict, list]:
    """Official Point-BERT key names -> ours, as the official ``load_model_from_ckpt`` maps them:
    every ``module.`` removed (DataParallel), ``transformer_q.`` (the query encoder of the
    pretraining model) and ``base_model.`` stripped. Returns (mapped, dropped): ``dropped``
    are the keys that are not the query encoder's (``transformer_k.*`` momentum copy,
    ``dvae.*``, ``queue``, ``transformer_q.cls_head.*``), under their names without ``module.``.
    A checkpoint already in our names (no prefix) maps to itself."""
    mapped, dropped = {}, []
    for key, value in state_dict.items():
        key = key.replace("module.", "")
        if key.startswith("transformer_q."):
            key = key[len("transformer_q."):]
            if key.startswith(_OFFICIAL_SKIPPED):
                dropped.append(key)
                continue
        elif key.startswith("base_model."):
            key = key[len("base_model."):]
        elif key.startswith(("transformer_k.", "dvae.", "queue")):
            dropped.append(key)
            continue
        mapped[key] = value
    return mapped, dropped


def load_pointbert_checkpoint(model: PointBERT, path) -> dict:
    """Load an official Point-BERT checkpoint (``Point-BERT.pth``) into the encoder.

    Weights live under ``base_model`` (or ``model``/``state_dict``), key names mapped by
    ``map_pointbert_keys``. Returns {'loaded', 'missing', 'unexpected', 'mismatched'}: keys
    loaded; ours that got nothing (e.g. our projection head ``head.*``); the file's that we do
    not have; ours whose shape differs ('name: file shape vs ours'; a compact encoder keeps
    only the matching ones). Mismatched keys are listed in 'unexpected' too.
    The file is a pickle (torch.load, weights_only=False): load only checkpoints you trust.
    """
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    for key in ("base_model", "model", "state_dict"):
        if isinstance(ckpt, dict) and key in ckpt and isinstance(ckpt[key], dict):
            ckpt = ckpt[key]
            break
    if not isinstance(ckpt, dict) or not all(torch.is_tensor(v) for v in ckpt.values()):
        raise ValueError(f"{path}: not a Point-BERT state dict (expected tensors under "
                         f"'base_model')")
    mapped, dropped = map_pointbert_keys(ckpt)
    own = model.state_dict()
    loadable = {k: v for k, v in mapped.items() if k in own and own[k].shape == v.shape}
    mismatched = [f"{k}: {tuple(v.shape)} vs {tuple(own[k].shape)}" for k, v in mapped.items()
                  if k in own and own[k].shape != v.shape]
    model.load_state_dict(loadable, strict=False)
    return {"loaded": sorted(loadable),
            "missing": sorted(k for k in own if k not in loadable),
            "unexpected": sorted([k for k in mapped if k not in loadable] + dropped),
            "mismatched": sorted(mismatched)}
