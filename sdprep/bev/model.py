"""BLOS-BEV: an LSS camera BEV backbone fused with a VGG-16 SD-map encoder (docs/model.md, "The model").

The model of docs/contract.md section 7. Camera branch (LSS, Philion & Fidler): an image trunk per
camera (``efficientnet-b0``: efficientnet-pytorch's B0 with LSS's camera head, reductions 4 and 5
joined at stride 16; ``small``: an 8-conv stack for CPU tests), a depth distribution over D bins
times C context features, lifted along each pixel's ray through the camera's intrinsics and
sensor-to-ego extrinsics and sum-pooled into the ego BEV grid of the store's tile. The paper's
channel plan with C = ``width``: a 4-stage BEV encoder (H: C, H/2: 2C, H/4: 4C, H/8: 8C) gives F_v2
(H/2, 2C) and F_v4 (H/8, 8C); the SD encoder (VGG-16's blocks 1-4) gives F_sd2 and F_sd4 at the
same scales. Fusion at H/2 and H/8: ``add``, ``concat`` (two 3x3 convs) or ``cross_attn`` (SD
features as queries, BEV features as keys / values). Decoder: the H/8 fused feature upsampled x4,
concatenated with the H/2 one, two convs, upsampled to H x W x N. Variants: ``lss`` (no SD),
``sd_only`` (no cameras) and the three fusions. Nothing is downloaded: ImageNet weights and other
initial weights come from local files (:mod:`sdprep.bev.checkpoint`). The variants and
:class:`ModelConfig` live in :mod:`sdprep.bev.config` (importable without torch) and are re-exported
here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from sdprep.bev.config import VARIANTS, ModelConfig, Variant
from sdprep.bev.weights import read_state
from sdprep.errors import ConfigError


def conv_bn(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    """3x3 conv, batch norm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class ImageTrunk(nn.Module):
    """The ``small`` trunk: a residual-free 8-conv stack, stride 16, for CPU tests and miniatures.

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


# efficientnet-pytorch's B0 modules LSS's camera encoder never runs: the 1x1 head conv to 1280
# channels, its batch norm and the ImageNet classifier (LSS stops after the last MBConv block).
B0_UNUSED: tuple[str, ...] = ("_conv_head", "_bn1", "_fc")


def _efficientnet_b0() -> Any:
    """``EfficientNet.from_name("efficientnet-b0")`` (random weights; nothing is downloaded)."""
    try:
        from efficientnet_pytorch import EfficientNet  # type: ignore[import-untyped]
    except ImportError:
        raise ConfigError(
            "the efficientnet-b0 image trunk needs the efficientnet-pytorch package: "
            "pip install --no-deps efficientnet-pytorch==0.7.1 (or use --image-trunk small)"
        ) from None
    return EfficientNet.from_name("efficientnet-b0")


class EfficientNetB0Trunk(nn.Module):
    """efficientnet-pytorch's EfficientNet-B0 feature layers, run as LSS's ``CamEncode`` runs them.

    The stem and the 16 MBConv blocks under efficientnet-pytorch's own module names (so its ImageNet
    file loads by name: :func:`sdprep.bev.checkpoint.load_image_weights`), with its drop-connect
    schedule; :data:`B0_UNUSED` is left out. ``forward`` returns the last two reductions: stride 16
    (112 channels) and stride 32 (320 channels), as ``extract_endpoints``' ``reduction_4`` and
    ``reduction_5``.
    """

    out_channels = 112 + 320

    def __init__(self) -> None:
        super().__init__()
        net = _efficientnet_b0()
        self._conv_stem: nn.Module = net._conv_stem
        self._bn0: nn.Module = net._bn0
        self._blocks: nn.ModuleList = net._blocks
        self._swish: nn.Module = net._swish
        self.drop_connect_rate = float(net._global_params.drop_connect_rate or 0.0)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B*K, 3, H, W) -> ((B*K, 112, H/16, W/16), (B*K, 320, H/32, W/32))."""
        x = self._swish(self._bn0(self._conv_stem(x)))
        reductions: list[torch.Tensor] = []
        prev = x
        n = len(self._blocks)
        for idx, block in enumerate(self._blocks):
            x = block(x, drop_connect_rate=self.drop_connect_rate * idx / n)
            if prev.shape[2] > x.shape[2]:  # the block reduced: keep the feature before it
                reductions.append(prev)
            prev = x
        return reductions[-1], x  # reduction_4 (stride 16), reduction_5 (stride 32, the last block)


class Up(nn.Module):
    """LSS's ``Up``: upsample the coarse feature to the fine one's size, concatenate, two 3x3 convs."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.conv = nn.Sequential(conv_bn(cin, cout), conv_bn(cout, cout))

    def forward(self, coarse: torch.Tensor, fine: torch.Tensor) -> torch.Tensor:
        """cat(fine, coarse upsampled to fine's size) -> (B, cout, h, w)."""
        up = F.interpolate(coarse, size=fine.shape[-2:], mode="bilinear", align_corners=True)
        out: torch.Tensor = self.conv(torch.cat([fine, up], dim=1))
        return out


class B0CamHead(nn.Module):
    """LSS's camera head on B0: reductions 5 and 4 joined at stride 16, then D depth bins + C context.

    ``up1`` joins them (512 channels), ``depthnet`` is the 1x1 conv to D + C.
    """

    def __init__(self, out_channels: int) -> None:
        super().__init__()
        self.up1 = Up(EfficientNetB0Trunk.out_channels, 512)
        self.depthnet = nn.Conv2d(512, out_channels, 1)

    def forward(self, feats: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """(reduction_4, reduction_5) -> (B*K, D + C, H/16, W/16)."""
        out: torch.Tensor = self.depthnet(self.up1(feats[1], feats[0]))
        return out


class LiftSplat(nn.Module):
    """Images + calibration -> BEV features (B, C, H, W) by LSS's lift (depth x context) and splat."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d0, d1, dd = cfg.depth_m
        self.depths = torch.arange(d0, d1, dd)
        n_out = len(self.depths) + cfg.lifted_channels
        self.trunk: nn.Module
        self.head: nn.Module
        if cfg.image_trunk == "efficientnet-b0":
            self.trunk, self.head = EfficientNetB0Trunk(), B0CamHead(n_out)
        else:
            small = ImageTrunk(cfg.width)
            self.trunk, self.head = small, nn.Conv2d(small.out_channels, n_out, 1)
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
    """Four stages: H (C), then each halving H, W and doubling C: H/2 (2C), H/4 (4C), H/8 (8C)."""

    def __init__(self, cin: int, width: int) -> None:
        super().__init__()
        c = width
        self.stem = nn.Sequential(conv_bn(cin, c), conv_bn(c, c))
        self.s2 = nn.Sequential(conv_bn(c, 2 * c, 2), conv_bn(2 * c, 2 * c))
        self.s4 = nn.Sequential(conv_bn(2 * c, 4 * c, 2), conv_bn(4 * c, 4 * c))
        self.s8 = nn.Sequential(conv_bn(4 * c, 8 * c, 2), conv_bn(8 * c, 8 * c))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """F_v2 at H/2 (2C) and F_v4 at H/8 (8C)."""
        f2 = self.s2(self.stem(x))
        return f2, self.s8(self.s4(f2))


def _vgg_block(cin: int, cout: int, convs: int, pool: bool) -> nn.Sequential:
    layers: list[nn.Module] = [nn.MaxPool2d(2)] if pool else []
    layers += [conv_bn(cin if i == 0 else cout, cout) for i in range(convs)]
    return nn.Sequential(*layers)


class SdEncoder(nn.Module):
    """VGG-16's first four blocks: F_sd2 is block 2's output (H/2, 2C), F_sd4 block 4's (H/8, 8C).

    2, 2, 3, 3 convs of C, 2C, 4C, 8C channels (batch-normed), each block after a max-pool but the
    first. VGG-16's fifth block (H/16) feeds no fusion and is left out.
    """

    def __init__(self, cin: int, width: int) -> None:
        super().__init__()
        c = width
        self.b1 = _vgg_block(cin, c, 2, pool=False)
        self.b2 = _vgg_block(c, 2 * c, 2, pool=True)
        self.b3 = _vgg_block(2 * c, 4 * c, 3, pool=True)
        self.b4 = _vgg_block(4 * c, 8 * c, 3, pool=True)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """F_sd2 at H/2 (2C) and F_sd4 at H/8 (8C)."""
        f2 = self.b2(self.b1(x))
        return f2, self.b4(self.b3(f2))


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
        self.fuse2 = Fusion(cfg.variant, 2 * w, kv_pool=4)
        self.fuse8 = Fusion(cfg.variant, 8 * w)
        self.up = nn.Sequential(conv_bn(8 * w + 2 * w, 2 * w), conv_bn(2 * w, 2 * w))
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
        load_weights_into(self, Path(path), "load_weights", read_state(Path(path), "load_weights"))


def load_weights_into(model: BlosBev, path: Path, what: str, state: dict[str, Any]) -> None:
    """A checkpoint's weights into ``model``, exactly, or one clear error."""
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(
            f"{what}: {path} does not fit a {model.cfg.variant} model of width {model.cfg.width} "
            f"with the {model.cfg.image_trunk} trunk on this store ({first}); use the --model / "
            "--width / --image-trunk it was trained with"
        ) from None


__all__ = ["VARIANTS", "BlosBev", "ModelConfig", "Variant"]
