"""Draws docs/figures/sd_polylines.png: a sample's stored SD polylines over its stored sd tile.

python docs/figures/make_vectors_figure.py [--workdir W]   (W reused when it holds the store)
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdprep.bev.polylines import sample_polylines
from sdprep.raster.vectors import VECTOR_CLASSES, read_shard
from sdprep.store import open_store
from sdprep.synthetic import Misalignment, WorldConfig
from sdprep.synthetic.prepare import build_and_prepare

OUT = Path(__file__).with_name("sd_polylines.png")
WORLD = WorldConfig(
    seed=4, n_scenes=4, keyframes_per_scene=8, image_width_px=64, misalignment=Misalignment(5.0, 2.0, 0.3)
)
MARGIN_PX = 12


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        store = work / "mini_train.zarr"
        if not store.exists():
            _, prepared = build_and_prepare(
                WORLD, work, ["mini_train"], sd_margin_px=MARGIN_PX, sd_channels=("road",), camera_cache=False
            )
            store = prepared.stores["mini_train"]
        draw(store, picks=(3, 17)).savefig(OUT, dpi=110)
    print(OUT)


def draw(store: Path, picks: tuple[int, ...]) -> plt.Figure:
    """Per picked sample the whole SD tile, then a zoom on the ego of the last one (pixels visible)."""
    root, m = open_store(store)
    t = m.sd_tile
    colours = plt.get_cmap("tab10")
    views = [(i, (t.x_min_m, t.x_max_m, t.y_min_m, t.y_max_m)) for i in picks]
    views.append((picks[-1], (-75.0, 15.0, -15.0, 20.0)))
    fig, axes = plt.subplots(
        len(views),
        1,
        figsize=(14, 2.6 * len(views) + 1.2),
        gridspec_kw={"height_ratios": [1] * len(picks) + [2.2]},
    )
    for ax, (i, (x0, x1, y0, y1)) in zip(np.atleast_1d(axes), views, strict=True):
        shard = read_shard(root["sd_polylines"], i // m.shard_size, str(store))
        polylines = sample_polylines(shard, i % m.shard_size, t, clip=False)  # as stored (SD tile range)
        lines, classes = polylines.lines, polylines.attrs["class"]
        sd = np.asarray(root["sd"][i]).max(axis=0)
        # rows grow to the left (+y): origin="lower" puts +y up, forward (+x) to the right
        ax.imshow(
            sd,
            cmap="Greys",
            vmin=0,
            vmax=1.25,
            origin="lower",
            interpolation="nearest",
            extent=(t.x_min_m, t.x_max_m, t.y_min_m, t.y_max_m),
        )
        seen = set()
        for line, c in zip(lines, classes.tolist(), strict=True):
            label = VECTOR_CLASSES[c] if c not in seen else None
            seen.add(c)
            ax.plot(line[:, 0], line[:, 1], "-", lw=0.9, color=colours(c), label=label)
            if x1 - x0 < 200:
                ax.plot(line[:, 0], line[:, 1], ".", ms=4, color=colours(c))
        m0 = m.tile
        ax.add_patch(
            plt.Rectangle(
                (m0.x_min_m, m0.y_min_m),
                m0.x_max_m - m0.x_min_m,
                m0.y_max_m - m0.y_min_m,
                fill=False,
                ls="--",
                lw=0.8,
                color="tab:red",
            )
        )
        ax.plot([0], [0], marker=">", color="red", ms=8)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        zoom = "zoom on the ego, vertices as dots: " if x1 - x0 < 200 else ""
        ax.set_title(
            f"sample {i}: {zoom}{len(lines)} polylines over the stored sd tile (grey, 2 m lines); "
            f"dashed: the tile without its {m.sd_margin_px}-px margin",
            fontsize=9,
        )
        ax.set_xlabel("x forward (m)")
        ax.set_ylabel("y left (m)")
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    main()
