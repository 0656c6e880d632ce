"""Draws docs/figures/split_map.png: train / val / dropped keyframes of geographically disjoint pairs.

Left: a generated v1.0-mini world (10 scenes of 40 keyframes on 2 x 2 districts; its official
mini_train / mini_val pair is printed); right: the real Argoverse 2 logs of ../shared/data/av2 (PIT),
where present. ``python docs/figures/make_split_figure.py [--workdir W]``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdprep.datasets import get_adapter
from sdprep.datasets.split_files import read_split_file
from sdprep.splits.run import SplitConfig, run_split
from sdprep.synthetic import WorldConfig, build_world

OUT = Path(__file__).with_name("split_map.png")
AV2 = Path(__file__).resolve().parents[3] / "shared" / "data" / "av2"
WORLD = WorldConfig(seed=2, n_scenes=10, keyframes_per_scene=40, image_width_px=64, blocks=(2, 2))
#: the generated world's scenes do not revisit streets, so a wide distance shows the buffer
MIN_DISTANCE_M = {"nuscenes": 250.0, "av2": 50.0}


def panel(
    ax: plt.Axes,
    dataset: str,
    root: Path,
    out: Path,
    version: str | None,
    title: str,
    city: str,
    val_share: float,
) -> None:
    cfg = SplitConfig(
        dataset=dataset,
        dataroot=root,
        version=version,
        out=out,
        min_distance_m=MIN_DISTANCE_M[dataset],
        val_share=val_share,
    )
    print("\n".join(run_split(cfg).lines()))
    doc = read_split_file(out)
    table = get_adapter(dataset).keyframe_table(root, version, 5)
    units = np.where(np.asarray(table.city) == city, np.asarray(table.unit), "")
    for name, members, colour in (
        ("train", doc.splits["train"], "tab:blue"),
        ("val", doc.splits["val"], "tab:orange"),
        ("dropped (buffer)", doc.dropped, "0.7"),
    ):
        sel = np.isin(units, members)
        ax.scatter(
            table.xy_m[sel, 0],
            table.xy_m[sel, 1],
            s=3,
            color=colour,
            label=f"{name}: {int(sel.sum())} keyframes",
        )
    lk = doc.leakage["cities"][city]["within"]
    ax.set_title(
        f"{title}\nwritten pair: val within 5 / 10 / 50 m of train: "
        f"{100 * lk['5']:.0f} / {100 * lk['10']:.0f} / {100 * lk['50']:.0f} %",
        fontsize=9,
    )
    ax.set_aspect("equal")
    ax.set_xlabel("map x (m)")
    ax.set_ylabel("map y (m)")
    ax.legend(fontsize=7, loc="best", markerscale=3)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        root = work / "world" / "nuscenes"
        if not root.exists():
            build_world(WORLD, work / "world", overwrite=True)
        panels = 2 if AV2.is_dir() else 1
        fig, axes = plt.subplots(1, panels, figsize=(7 * panels, 6.5))
        axes = np.atleast_1d(axes)
        panel(
            axes[0],
            "nuscenes",
            root,
            work / "geo_nus.json",
            "v1.0-mini",
            f"generated world, {WORLD.n_scenes} scenes, min distance {MIN_DISTANCE_M['nuscenes']:g} m",
            "boston-seaport",
            val_share=0.25,
        )
        if panels == 2:
            panel(
                axes[1],
                "av2",
                AV2,
                work / "geo_av2.json",
                None,
                f"real av2 logs (shared data): PIT, stride 5, min distance {MIN_DISTANCE_M['av2']:g} m",
                "PIT",
                val_share=0.3,
            )
        fig.tight_layout()
        fig.savefig(OUT, dpi=110)
    print(OUT)


if __name__ == "__main__":
    main()
