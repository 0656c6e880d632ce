"""Draws docs/figures/maptrv2_export.png: two infos of `sdprep export maptrv2`, GT vectors over the SD prior.

Left: a keyframe of the demo world (nuScenes format, MapTRv2's LiDAR patch frame); right: a frame of a
real Argoverse 2 log of ../shared/data/av2 (ego frame), its real SD roads aligned with --refine.

python docs/figures/make_maptrv2_figure.py [--workdir W]   (W reused when it holds the exports)
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
from matplotlib.figure import Figure

from sdprep.align import AlignConfig, align_city
from sdprep.export.config import MaptrExportConfig
from sdprep.export.figures import draw_info
from sdprep.export.maptrv2 import export_maptrv2, read_infos
from sdprep.synthetic import WorldConfig
from sdprep.synthetic.prepare import build_and_prepare

OUT = Path(__file__).with_name("maptrv2_export.png")
SHARED = Path(__file__).resolve().parents[3] / "shared" / "data"
WORLD = WorldConfig(seed=4, n_scenes=3, keyframes_per_scene=8, image_width_px=64)
AV2_LOG = "3bffdcff-c3a7-38b6-a0f2-64196d130958"


def nuscenes_export(work: Path) -> Path:
    out = work / "nuscenes_map_infos_temporal_train.pkl"
    if not out.exists():
        world, prepared = build_and_prepare(WORLD, work, [])
        export_maptrv2(
            MaptrExportConfig("nuscenes", world.dataroot, prepared.align_dir, out, split="mini_train")
        )
    return out


def av2_export(work: Path) -> Path:
    out = work / "av2_map_infos_train.pkl"
    if not out.exists():
        split = work / "av2" / "train"
        split.mkdir(parents=True, exist_ok=True)
        if not (split / AV2_LOG).exists():
            (split / AV2_LOG).symlink_to((SHARED / "av2" / AV2_LOG).resolve(), target_is_directory=True)
        align_city(
            AlignConfig(
                dataset="av2",
                city="PIT",
                dataroot=work / "av2",
                osm=SHARED / "osm" / "av2_PIT_sd.osm.gz",
                out=work / "align_av2",
                refine=True,
            )
        )
        export_maptrv2(
            MaptrExportConfig("av2", work / "av2", work / "align_av2", out, split="train", frame_stride=50)
        )
    return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        demo = read_infos(nuscenes_export(work))
        crossings = [len(i["annotation"]["ped_crossing"]) for i in demo["infos"]]  # the busiest keyframe
        panels = [(demo, crossings.index(max(crossings))), (read_infos(av2_export(work)), 30)]
        fig = Figure(figsize=(11, 8.5))
        for k, (doc, i) in enumerate(panels):
            ax = fig.add_subplot(1, 2, k + 1)
            meta, info = doc["metadata"], doc["infos"][i]
            draw_info(ax, info, meta["dataset"], meta["pc_range"])
            res = info["sd_map"]["residual_m"]["median"]
            ax.set_title(
                f"{meta['dataset']} ({'demo world' if k == 0 else 'real log'}), {info['sd_map']['city']}\n"
                f"frame: {meta['frame'].split(':')[0]}; alignment residual median {res:.2f} m",
                fontsize=9,
            )
        fig.text(
            0.01,
            0.01,
            "grey: sd_raster of sd_map (0.25 m/px); black dashed: sd_map polylines; colours: annotation; "
            "box: the GT patch (pc_range); triangle: the frame's origin. Drawn forward up.",
            fontsize=8,
        )
        fig.tight_layout(rect=(0, 0.03, 1, 1))
        fig.savefig(OUT, dpi=90)
    print(OUT)


if __name__ == "__main__":
    main()
