"""Makes docs/figures/verify_sample.png and verify_overview.png with `sdprep verify` on a generated store."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from sdprep.align import AlignConfig, align_city
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.synthetic import Misalignment, WorldConfig, build_world
from sdprep.verify import verify_store

HERE = Path(__file__).parent


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        world = build_world(
            WorldConfig(
                seed=12,
                n_scenes=4,
                keyframes_per_scene=8,
                image_width_px=64,
                misalignment=Misalignment(8.0, 0.0, 0.4),
            ),
            t / "w",
        )
        align_city(
            AlignConfig(
                dataset="nuscenes",
                city="boston",
                dataroot=world.dataroot,
                osm=world.osm_paths[-1],
                out=t / "a",
                refine=True,
            )
        )
        rasterize(
            RasterConfig(dataset="nuscenes", dataroot=world.dataroot, align_dir=t / "a", store=t / "s.zarr")
        )
        report = verify_store(t / "s.zarr", t / "v", samples=4)
        sample = next(p for p in report.figures if p.parent.name == "samples")
        shutil.copy(sample, HERE / "verify_sample.png")
        shutil.copy(t / "v" / "overview_boston-seaport.png", HERE / "verify_overview.png")
        shutil.copy(t / "v" / "contact_sheet.png", HERE / "verify_contact_sheet.png")
    print(HERE / "verify_sample.png", HERE / "verify_overview.png")


if __name__ == "__main__":
    main()
