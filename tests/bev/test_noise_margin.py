"""The SD margin that ``--noise`` needs: computed, checked against the perturbation itself, warned about."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cv2")

from sdprep.bev.noise import (  # noqa: E402
    SdNoise,
    perturb_sd,
    required_margin_m,
    required_margin_px,
    sd_margin_warning,
)
from sdprep.frames.tile import TileSpec  # noqa: E402
from sdprep.store import open_store  # noqa: E402


def test_margin_of_the_papers_noise_on_the_default_tile():
    # far corner (200, 48) rotated by 10 deg: y = 200 sin 10 + 48 cos 10 = 82.0 m, 34.0 m out, + 10 m shift
    expected = 200 * math.sin(math.radians(10)) + 48 * math.cos(math.radians(10)) - 48 + 10
    assert required_margin_m(SdNoise(), TileSpec()) == pytest.approx(expected, abs=1e-3)
    assert required_margin_px(SdNoise(), TileSpec()) == 45
    assert required_margin_px(SdNoise(), TileSpec(res_m_per_px=0.5)) == 89
    assert required_margin_m(SdNoise(0.0, 0.0), TileSpec()) == 0.0
    assert required_margin_m(SdNoise(5.0, 0.0), TileSpec()) == 5.0


@pytest.mark.parametrize("shrink", [0, 2])
def test_the_margin_is_what_the_perturbation_reads(shrink):
    """An all-road SD tile perturbed at the noise's extremes stays all road with the margin, not without."""
    tile = TileSpec(-40.0, 40.0, -12.0, 12.0, 1.0)
    noise = SdNoise(4.0, 10.0)
    m = required_margin_px(noise, tile) - shrink
    sd = np.ones((1, tile.height_px + 2 * m, tile.width_px + 2 * m), np.uint8)
    ego = (tile.width_px / 2, tile.height_px / 2)
    worst = 1.0
    for yaw in (-10.0, 10.0):
        for angle in np.linspace(0, 2 * np.pi, 16, endpoint=False):
            shift = (4.0 * np.cos(angle), 4.0 * np.sin(angle), math.radians(yaw))
            out = perturb_sd(sd, m, 1.0, shift, tile.shape, ego)
            worst = min(worst, float(out.mean()))
    if shrink == 0:
        assert worst == 1.0
    else:
        assert worst < 1.0


def test_train_noise_warns_when_the_store_margin_is_too_small(bev_stores):
    store = bev_stores["mini_train"]  # 10 px of margin: the default noise needs 45
    manifest = open_store(store).manifest
    line = sd_margin_warning(manifest, store)
    assert line is not None and "needs 45 px" in line and "--sd-margin 45" in line
    assert "\n" not in line
    assert sd_margin_warning(manifest, store, SdNoise(2.0, 1.0)) is None


@pytest.mark.parametrize("rank", [0, 1])
def test_train_itself_warns_of_the_margin_on_rank_0_only(bev_stores, tmp_path, monkeypatch, rank):
    """The library's train (not only the CLI) logs the margin warning, once, and only on rank 0."""
    pytest.importorskip("torch")
    from sdprep.bev.config import TrainConfig
    from sdprep.bev.distributed import Ranks
    from sdprep.bev.train import train

    class OtherRank(Ranks):
        """One process that is not rank 0 (what a torchrun rank > 0 is to the rank-0 checks)."""

        @property
        def writes(self) -> bool:
            return False

    if rank:
        monkeypatch.setattr(Ranks, "start", classmethod(lambda cls, device: OtherRank(0, 1, "cpu")))
    cfg = TrainConfig.from_recipe(
        "cpu-miniature",
        bev_stores["mini_train"],
        tmp_path / "run",
        variant="sd_only",
        width=4,
        steps=1,
        batch_size=2,
        workers=0,
        noise=True,
    )
    lines: list[str] = []
    train(cfg, log=lines.append)
    warned = [ln for ln in lines if "needs 45 px" in ln and "--sd-margin 45" in ln]
    assert len(warned) == (0 if rank else 1), lines
    assert (not rank) == any(ln.startswith("wrote ") for ln in lines)
