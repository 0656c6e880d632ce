"""Draws docs/figures/tiles.png: stored tiles (GT channels + SD) beside the devkit's get_map_mask."""

from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdprep.store import open_store
from sdprep.synthetic import Misalignment, World, WorldConfig
from sdprep.synthetic.prepare import build_and_prepare
from sdprep.verify.figures import paint  # the colours of sdprep verify's overlays

OUT = Path(__file__).with_name("tiles.png")
# 4 scenes x 8 keyframes, small cameras; OSM off by 5 / 2 m and 0.3 deg (align --refine undoes it)
WORLD = WorldConfig(
    seed=4, n_scenes=4, keyframes_per_scene=8, image_width_px=64, misalignment=Misalignment(5.0, 2.0, 0.3)
)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        world, prepared = build_and_prepare(WORLD, Path(tmp), ["mini_train"])
        fig = draw_tiles(world, prepared.stores["mini_train"], picks=(2, 9, 20))
    fig.savefig(OUT, dpi=100)
    print(OUT)


def draw_tiles(world: World, store: Path, picks: tuple[int, ...]) -> plt.Figure:
    """One row per picked sample: the store's GT + SD tile, and the devkit's GT of the same patch."""
    from nuscenes.map_expansion.map_api import NuScenesMap

    root, manifest = open_store(store)
    names = list(manifest.gt_channels)
    nmap = NuScenesMap(dataroot=str(world.dataroot), map_name=world.city)
    tile = manifest.tile
    fig, axes = plt.subplots(len(picks), 2, figsize=(16, 2.4 * len(picks)))
    for row, i in enumerate(picks):
        patch, angle = tile.devkit_patch(np.asarray(root["pose"][i]))
        dev = nmap.get_map_mask(patch, angle, names, canvas_size=tile.shape)
        panels = (
            (
                paint(root["gt"][i], root["sd"][i][0] > 0, names),
                f"sdprep store: sample {i} GT + SD road (red)",
            ),
            (
                paint(dev, np.zeros(dev.shape[1:], bool), names),
                "devkit get_map_mask, same patch (centre moved half a pixel)",
            ),
        )
        for ax, (img, title) in zip(axes[row], panels, strict=True):
            ax.imshow(img, extent=(-200, 200, -48, 48), interpolation="nearest")
            ax.plot(0, 0, marker=">", color="lime", ms=9)
            ax.set_title(title, fontsize=9)
            ax.set_xticks(range(-200, 201, 50))
            ax.tick_params(labelsize=7)
    fig.suptitle(
        "ego-centred tiles, 400 m x 96 m at 1 m/px; forward to the right, left up (rows flipped for "
        "display); grey road_segment (junctions), blue lane, white lane_divider, yellow road_divider",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    main()
