"""Draws docs/figures/align_local.png: the local correction of a deformed generated world.

The world's OSM carries a misalignment and a smooth 5 m deformation (waves of 600-960 m wavelength);
`align --refine` fits the city-wide similarity, then the local field (docs/align.md). With
``--real DATA_DIR`` it draws the real Pittsburgh data instead (av2 logs and P-MapNet's SD roads of
``DATA_DIR``, e.g. ../shared/data) to ``align_local_pit.png``.

    python docs/figures/make_local_figure.py [--real ../shared/data]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from sdprep.align import AlignConfig, align_city, read_skeleton
from sdprep.align.figures import draw_local_field
from sdprep.datasets import get_adapter
from sdprep.synthetic import Deformation, Misalignment, WorldConfig, build_world

HERE = Path(__file__).parent
WORLD = WorldConfig(
    seed=3,
    n_scenes=2,
    keyframes_per_scene=2,
    image_width_px=64,
    misalignment=Misalignment(5.0, 3.0, 0.5),
    deformation=Deformation(max_shift_m=5.0, scale_m=400.0),
    osm_formats=("osm.pbf",),
)


def _draw(cfg: AlignConfig, out: Path) -> None:
    result = align_city(cfg)
    print("\n".join(result.summary_lines()))
    surface = get_adapter(cfg.dataset).road_surface(cfg.dataroot, result.record.city)
    print(draw_local_field(result.record, surface, read_skeleton(result.skeleton_path), out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", type=Path, help="the shared data folder (av2/ and osm/) to draw PIT from")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.real is None:
            world = build_world(WORLD, Path(tmp) / "world")
            osm = world.osm_paths[0]
            cfg = AlignConfig("nuscenes", world.city, world.dataroot, osm, Path(tmp) / "align", refine=True)
            _draw(cfg, HERE / "align_local.png")
            return
        root = Path(tmp) / "av2" / "train"  # an av2 dataroot: <split>/<log_id>/
        root.mkdir(parents=True)
        for log in sorted((args.real / "av2").glob("*-*-*-*-*")):
            (root / log.name).symlink_to(log.resolve())
        osm = args.real / "osm" / "av2_PIT_sd.osm.gz"
        cfg = AlignConfig("av2", "PIT", root.parent, osm, Path(tmp) / "align", refine=True)
        _draw(cfg, HERE / "align_local_pit.png")


if __name__ == "__main__":
    main()
