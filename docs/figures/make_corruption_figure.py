"""Draws docs/figures/sd_corruptions.png: one real nuScenes sample, clean and under every corruption.

The real boston-seaport HD-map excerpt and real OSM of ../shared/data/nuscenes-real-subset, aligned
(``--refine``) and rasterized (one scene, per-class SD channels, SD polylines); its keyframe
``PICK`` as ``StoreDataset(sd_corruption=...)`` returns it: the ``sd`` tile drawn from the corrupted
polylines (grey) and the polylines (one colour per road class), clean in the first row, then each
member of the suite at severities 1, 2, 3 (seed 0).

python docs/figures/make_corruption_figure.py [--workdir W]   (W reused when it holds the store)
"""

from __future__ import annotations

import argparse
import gzip
import json
import shutil
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdprep.align.pipeline import AlignConfig, align_city
from sdprep.bev.dataset import StoreDataset
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.raster.vectors import VECTOR_CLASSES
from sdprep.sdprior import CORRUPTIONS, SEVERITIES

OUT = Path(__file__).with_name("sd_corruptions.png")
SHARED = Path(__file__).resolve().parents[3] / "shared" / "data" / "nuscenes-real-subset"
CITY = "boston-seaport"
SCENE = "scene-0103"
PICK = 20  # a keyframe of the scene with a junction ahead
CHANNELS = ("primary", "secondary", "tertiary", "minor", "service")


def build_store(work: Path) -> Path:
    """The scene's store under ``work`` (reused when there)."""
    store = work / "real.zarr"
    if store.exists():
        return store
    root = work / "dataroot"
    shutil.copytree(SHARED / "v1.0-mini", root / "v1.0-mini")
    (root / "maps" / "expansion").mkdir(parents=True)
    for png in (SHARED / "maps").glob("*.png"):
        shutil.copy(png, root / "maps" / png.name)
    with gzip.open(SHARED / "maps" / "expansion" / f"{CITY}.json.gz") as fh:
        (root / "maps" / "expansion" / f"{CITY}.json").write_bytes(fh.read())
    align_city(
        AlignConfig(
            dataset="nuscenes", city=CITY, dataroot=root, osm=SHARED / f"{CITY}.osm.gz", out=work / "align"
        )
    )
    split = work / "split.json"
    split.write_text(json.dumps({"one": [SCENE]}))
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=root,
            align_dir=work / "align",
            store=store,
            split="one",
            split_file=split,
            sd_channels=CHANNELS,
            sd_margin_px=16,
            camera_cache=False,
        )
    )
    return store


def panel(ax: plt.Axes, ds: StoreDataset, title: str) -> None:
    item = ds[PICK]
    t = ds.tile
    sd = item["sd"].numpy().max(axis=0)
    ax.imshow(
        sd,
        cmap="Greys",
        vmin=0,
        vmax=1.3,
        origin="lower",
        extent=(t.x_min_m, t.x_max_m, t.y_min_m, t.y_max_m),
    )
    colours = plt.get_cmap("tab10")
    for line, cls, osm_id in zip(
        item["sd_polylines"],
        item["sd_polyline_class"].tolist(),
        item["sd_polyline_osm_id"].tolist(),
        strict=True,
    ):
        xy = line.numpy()
        ax.plot(xy[:, 0], xy[:, 1], lw=0.7, color=colours(cls), ls="--" if osm_id < 0 else "-")
    ax.plot([0], [0], marker=">", color="red", ms=5)
    ax.set_xlim(t.x_min_m, t.x_max_m)
    ax.set_ylim(t.y_min_m, t.y_max_m)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=8, loc="left")


def gt(ax: plt.Axes, ds: StoreDataset) -> None:
    """The sample's GT (the real HD map's layers, one shade each), for reference."""
    g = ds[PICK]["gt"].numpy()
    t = ds.tile
    shade = (g * np.arange(1, len(g) + 1)[:, None, None]).max(axis=0)
    extent = (t.x_min_m, t.x_max_m, t.y_min_m, t.y_max_m)
    ax.imshow(shade, cmap="Blues", vmin=0, vmax=len(g) + 1, origin="lower", extent=extent)
    ax.plot([0], [0], marker=">", color="red", ms=5)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"GT ({', '.join(ds.manifest.gt_channels)}), for reference", fontsize=8, loc="left")


def draw(store: Path) -> plt.Figure:
    rows = [("clean", None)] + [(m.name, m) for m in CORRUPTIONS]
    fig, axes = plt.subplots(len(rows), len(SEVERITIES), figsize=(15, 1.55 * len(rows) + 0.6))
    for r, (name, member) in enumerate(rows):
        for c, level in enumerate(SEVERITIES):
            ax = axes[r, c]
            if member is None:
                if c == 0:
                    panel(ax, StoreDataset(store, vectors=True), f"clean (stored), sample {PICK} of {SCENE}")
                elif c == 1:
                    gt(ax, StoreDataset(store))
                else:
                    ax.axis("off")
                continue
            spec = f"{name}:{level}"
            value = member.magnitude(level)
            panel(
                ax, StoreDataset(store, vectors=True, sd_corruption=spec), f"{spec}  ({value:g}{member.unit})"
            )
    handles = [
        plt.Line2D([], [], color=plt.get_cmap("tab10")(k), label=c) for k, c in enumerate(VECTOR_CLASSES)
    ]
    handles.append(plt.Line2D([], [], color="k", ls="--", label="phantom way (outdated)"))
    fig.legend(
        handles=handles, loc="upper right", bbox_to_anchor=(1.0, 0.975), ncol=8, fontsize=8, frameon=False
    )
    fig.suptitle(
        "Real nuScenes boston-seaport + real OSM: the SD prior (sd tile grey, polylines by class; ego red, "
        "forward right, left up) under the corruption suite, severities 1/2/3, seed 0",
        fontsize=9,
        x=0.01,
        y=0.995,
        ha="left",
    )
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        draw(build_store(work)).savefig(OUT, dpi=100)
    print(OUT)


if __name__ == "__main__":
    main()
