"""Draws docs/figures/tiles.png: stored tiles (GT channels + SD) beside the devkit's get_map_mask."""

from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdprep.align import AlignConfig, align_city
from sdprep.frames import TileSpec
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.store import open_store
from sdprep.synthetic import Misalignment, WorldConfig, build_world
from sdprep.verify.figures import paint  # the colours of sdprep verify's overlays

OUT = Path(__file__).with_name("tiles.png")


def main() -> None:
    from nuscenes.map_expansion.map_api import NuScenesMap

    with tempfile.TemporaryDirectory() as tmp:
        world = build_world(
            WorldConfig(
                seed=4,
                n_scenes=4,
                keyframes_per_scene=8,
                image_width_px=64,
                misalignment=Misalignment(5.0, 2.0, 0.3),
            ),
            Path(tmp) / "w",
        )
        align_city(
            AlignConfig(
                dataset="nuscenes",
                city="boston",
                dataroot=world.dataroot,
                osm=world.osm_paths[-1],
                out=Path(tmp) / "a",
                refine=True,
            )
        )
        store = Path(tmp) / "s.zarr"
        rasterize(
            RasterConfig(dataset="nuscenes", dataroot=world.dataroot, align_dir=Path(tmp) / "a", store=store)
        )
        root = open_store(store)
        names = root.attrs["sdprep"]["gt_channels"]
        nmap = NuScenesMap(dataroot=str(world.dataroot), map_name="boston-seaport")
        tile = TileSpec()
        picks = [2, 9, 20]
        fig, axes = plt.subplots(len(picks), 2, figsize=(16, 2.4 * len(picks)))
        for row, i in enumerate(picks):
            pose = np.asarray(root["pose"][i])
            patch, angle = tile.devkit_patch(pose)
            dev = nmap.get_map_mask(patch, angle, names, canvas_size=tile.shape)
            for col, (img, title) in enumerate(
                (
                    (
                        paint(root["gt"][i], root["sd"][i][0] > 0, names),
                        f"sdprep store: sample {i} GT + SD road (red)",
                    ),
                    (
                        paint(dev, np.zeros(dev.shape[1:], bool), names),
                        "devkit get_map_mask, same patch (centre moved half a pixel)",
                    ),
                )
            ):
                ax = axes[row, col]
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
        fig.savefig(OUT, dpi=100)
    print(OUT)


if __name__ == "__main__":
    main()
