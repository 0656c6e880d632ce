"""BLOS-BEV: an LSS camera BEV backbone fused with a VGG-16-style SD-map encoder.

The model of docs/contract.md section 7. Camera branch (LSS, Philion & Fidler): an image trunk per
camera, a depth distribution over ``depth_bins`` times context features, lifted along each pixel's
ray through the camera's intrinsics and sensor-to-ego extrinsics and sum-pooled into the ego BEV
grid of the store's tile. A 4-stage BEV encoder gives features at H, H/2, H/4, H/8. The SD encoder
(VGG-16 blocks) gives features at H/2 and H/8. Fusion at H/2 and H/8: ``add``, ``concat`` (two 3x3
convs) or ``cross_attn`` (SD features as queries, BEV features as keys / values). Decoder: the H/8
fused feature upsampled x4, concatenated with the H/2 one, two convs, upsampled to H x W x N.
Variants: ``lss`` (no SD), ``sd_only`` (no cameras) and the three fusions. Trunks are plain torch
(no weights are downloaded; ``load_weights`` takes a local file). The variants and
:class:`ModelConfig` live in :mod:`sdprep.bev.config` (importable without torch) and are re-exported
here.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from sdprep.bev.config import VARIANTS, ModelConfig, Variant


def conv_bn(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv, batch norm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class ImageTrunk(nn.Module):
    """A small residual-free conv trunk, stride 16 (plain torch, in place of LSS's EfficientNet).

    Channels ``width / 2`` at stride 2 up to ``4 width`` at stride 16 (32 ... 256 at width 64).
    """

    def __init__(self, width: int = 64) -> None:
        super().__init__()
        c = [width // 2, width, 2 * width, 4 * width]
        self.out_channels = c[-1]
        self.net = nn.Sequential(
            conv_bn(3, c[0], 2),
            conv_bn(c[0], c[0]),
            conv_bn(c[0], c[1], 2),
            conv_bn(c[1], c[1]),
            conv_bn(c[1], c[2], 2),
            conv_bn(c[2], c[2]),
            conv_bn(c[2], c[3], 2),
            conv_bn(c[3], c[3]),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B*K, 3, H, W) -> (B*K, 4 width, H/16, W/16)."""
        out: torch.Tensor = self.net(x)
        return out


class LiftSplat(nn.Module):
    """Images + calibration -> BEV features (B, C, H, W) by LSS's lift (depth x context) and splat."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d0, d1, dd = cfg.depth_m
        self.depths = torch.arange(d0, d1, dd)
        self.trunk = ImageTrunk(cfg.width)
        self.head = nn.Conv2d(self.trunk.out_channels, len(self.depths) + cfg.lifted_channels, 1)
        fh, fw = cfg.image_hw[0] // 16, cfg.image_hw[1] // 16
        v, u = torch.meshgrid((torch.arange(fh) + 0.5) * 16, (torch.arange(fw) + 0.5) * 16, indexing="ij")
        self.register_buffer("pixels", torch.stack([u, v, torch.ones_like(u)], dim=-1), persistent=False)

    def geometry(self, intrinsics: torch.Tensor, sensor_to_ego: torch.Tensor) -> torch.Tensor:
        """Ego points (B, K, D, fH, fW, 3) of every frustum cell."""
        rays = torch.einsum("bkij,hwj->bkhwi", torch.linalg.inv(intrinsics), self.pixels)
        depth = self.depths.to(rays)
        pts_cam = rays[:, :, None] * depth[None, None, :, None, None, None]
        rot, trans = sensor_to_ego[..., :3, :3], sensor_to_ego[..., :3, 3]
        return torch.einsum("bkij,bkdhwj->bkdhwi", rot, pts_cam) + trans[:, :, None, None, None, :]

    def forward(
        self, images: torch.Tensor, intrinsics: torch.Tensor, sensor_to_ego: torch.Tensor
    ) -> torch.Tensor:
        """(B, K, 3, h, w), (B, K, 3, 3), (B, K, 4, 4) -> (B, C, H, W)."""
        b, k = images.shape[:2]
        feat = self.head(self.trunk(images.flatten(0, 1)))
        n_d = len(self.depths)
        depth = feat[:, :n_d].softmax(dim=1)
        ctx = feat[:, n_d:]
        frustum = depth[:, None] * ctx[:, :, None]  # (B*K, C, D, fH, fW)
        c = frustum.shape[1]
        frustum = frustum.view(b, k, c, n_d, *frustum.shape[-2:]).permute(0, 1, 3, 4, 5, 2).reshape(-1, c)
        pts = self.geometry(intrinsics, sensor_to_ego).reshape(b, -1, 3)
        h, w = self.cfg.bev_hw
        ix = torch.floor((pts[..., 0] - self.cfg.x_min_m) / self.cfg.res_m).long()
        iy = torch.floor((pts[..., 1] - self.cfg.y_min_m) / self.cfg.res_m).long()
        keep = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        batch = torch.arange(b, device=images.device)[:, None].expand_as(ix)
        flat = (batch * h * w + iy * w + ix)[keep]
        bev = torch.zeros(b * h * w, c, device=images.device, dtype=frustum.dtype)
        bev.index_add_(0, flat, frustum[keep.reshape(-1)])
        return bev.view(b, h, w, c).permute(0, 3, 1, 2).contiguous()


class BevEncoder(nn.Module):
    """Four stages: H (stem), H/2, H/4, H/8."""

    def __init__(self, cin: int, width: int) -> None:
        super().__init__()
        self.stem = nn.Sequential(conv_bn(cin, width), conv_bn(width, width))
        self.s2 = nn.Sequential(conv_bn(width, width, 2), conv_bn(width, width))
        self.s4 = nn.Sequential(conv_bn(width, 2 * width, 2), conv_bn(2 * width, 2 * width))
        self.s8 = nn.Sequential(conv_bn(2 * width, 4 * width, 2), conv_bn(4 * width, 4 * width))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features at H/2 (width) and H/8 (4 width)."""
        f2 = self.s2(self.stem(x))
        return f2, self.s8(self.s4(f2))


class SdEncoder(nn.Module):
    """VGG-16-style blocks (2, 2, 3 convs, max-pool after each): features at H/2 and H/8."""

    def __init__(self, cin: int, width: int) -> None:
        super().__init__()
        self.b1 = nn.Sequential(conv_bn(cin, width), conv_bn(width, width), nn.MaxPool2d(2))
        self.b2 = nn.Sequential(conv_bn(width, 2 * width), conv_bn(2 * width, 2 * width), nn.MaxPool2d(2))
        self.b3 = nn.Sequential(
            conv_bn(2 * width, 4 * width),
            conv_bn(4 * width, 4 * width),
            conv_bn(4 * width, 4 * width),
            nn.MaxPool2d(2),
        )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Features at H/2 (width) and H/8 (4 width)."""
        f2 = self.b1(x)
        return f2, self.b3(self.b2(f2))


class Fusion(nn.Module):
    """BEV and SD features of one stage -> fused features of the same shape."""

    def __init__(self, kind: Variant, channels: int, kv_pool: int = 1) -> None:
        super().__init__()
        self.kind = kind
        if kind == "add":
            self.proj = nn.Conv2d(channels, channels, 1)
        elif kind == "concat":
            self.net = nn.Sequential(conv_bn(2 * channels, channels), conv_bn(channels, channels))
        elif kind == "cross_attn":
            self.attn = nn.MultiheadAttention(channels, num_heads=4, batch_first=True)
            self.norm = nn.LayerNorm(channels)
            self.kv_pool = kv_pool

    def forward(self, bev: torch.Tensor | None, sd: torch.Tensor | None) -> torch.Tensor:
        """Fused (B, C, h, w)."""
        if self.kind == "lss":
            assert bev is not None
            return bev
        if self.kind == "sd_only":
            assert sd is not None
            return sd
        assert bev is not None and sd is not None
        if self.kind == "add":
            out: torch.Tensor = bev + self.proj(sd)
            return out
        if self.kind == "concat":
            out = self.net(torch.cat([bev, sd], dim=1))
            return out
        b, c, h, w = sd.shape
        q = sd.flatten(2).transpose(1, 2)
        kv_map = F.avg_pool2d(bev, self.kv_pool) if self.kv_pool > 1 else bev
        kv = kv_map.flatten(2).transpose(1, 2)
        att, _ = self.attn(q, kv, kv, need_weights=False)
        fused: torch.Tensor = self.norm(q + att).transpose(1, 2).reshape(b, c, h, w)
        return fused


class BlosBev(nn.Module):
    """The whole model; ``forward`` returns logits (B, N, H, W)."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        self.lift = LiftSplat(cfg) if cfg.uses_cameras else None
        self.bev = BevEncoder(cfg.lifted_channels, w) if cfg.uses_cameras else None
        self.sd = SdEncoder(cfg.sd_channels, w) if cfg.uses_sd else None
        # cross-attention at H/2 attends to BEV keys pooled to H/8 (48 x 200 queries x 600 keys)
        self.fuse2 = Fusion(cfg.variant, w, kv_pool=4)
        self.fuse8 = Fusion(cfg.variant, 4 * w)
        self.up = nn.Sequential(conv_bn(4 * w + w, 2 * w), conv_bn(2 * w, 2 * w))
        self.out = nn.Conv2d(2 * w, cfg.n_classes, 1)

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Logits (B, N, H, W) from a Dataset batch (``images``... for cameras, ``sd`` for SD)."""
        bev2 = bev8 = sd2 = sd8 = None
        if self.lift is not None and self.bev is not None:
            grid = self.lift(batch["images"], batch["intrinsics"], batch["sensor_to_ego"])
            bev2, bev8 = self.bev(grid)
        if self.sd is not None:
            sd2, sd8 = self.sd(batch["sd"].float())
        f2, f8 = self.fuse2(bev2, sd2), self.fuse8(bev8, sd8)
        x = torch.cat(
            [F.interpolate(f8, size=f2.shape[-2:], mode="bilinear", align_corners=False), f2], dim=1
        )
        x = self.up(x)
        x = F.interpolate(x, size=self.cfg.bev_hw, mode="bilinear", align_corners=False)
        out: torch.Tensor = self.out(x)
        return out

    def loss(self, logits: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
        """Binary cross-entropy over all classes and pixels (``gt`` 0/1, any dtype)."""
        return F.binary_cross_entropy_with_logits(logits, gt.to(logits.dtype))

    def load_weights(self, path: Path) -> None:
        """Load a local state dict (no downloads; read as data only, as every checkpoint is)."""
        from sdprep.bev.checkpoint import load_weights_into, read_state

        load_weights_into(self, Path(path), "load_weights", read_state(Path(path), "load_weights"))


__all__ = ["VARIANTS", "BlosBev", "ModelConfig", "Variant"]
