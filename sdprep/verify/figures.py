"""The PNGs of ``sdprep verify``: per-sample overlays, a contact sheet, per-city overviews."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdprep.align.figures import draw_local_field
from sdprep.align.skeleton import read_skeleton
from sdprep.core.arrays import CITY, GT, POSE, SAMPLE_TOKEN, SD
from sdprep.core.surface import RoadSurface
from sdprep.datasets.base import get_adapter
from sdprep.frames.tile import TileSpec
from sdprep.records import AlignmentRecord, ResidualStats, StoreManifest

# GT channel colours (RGB) and the SD road colour; later channels paint over earlier ones.
GT_COLOURS = {
    "road_segment": (0.45, 0.45, 0.45),
    "drivable_area": (0.45, 0.45, 0.45),
    "lane": (0.25, 0.4, 0.7),
    "lane_divider": (1.0, 1.0, 1.0),
    "road_divider": (1.0, 0.8, 0.0),
    "road_boundary": (1.0, 0.55, 0.0),
}
PAINT_ORDER = ("drivable_area", "road_segment", "lane", "lane_divider", "road_boundary", "road_divider")
SD_COLOUR = (0.9, 0.1, 0.1)
ORIENTATION = "forward to the right, left up (store rows grow to the left; flipped for display)"


def paint(gt: NDArray[np.uint8], sd_road: NDArray[np.bool_], names: Sequence[str]) -> NDArray[np.float64]:
    """RGB (H, W, 3) of the GT channels with the SD road over them, rows flipped so that left is up."""
    img = np.zeros((*gt.shape[1:], 3))
    for name in PAINT_ORDER:
        if name in names:
            img[gt[names.index(name)] > 0] = GT_COLOURS[name]
    img[sd_road] = SD_COLOUR
    return img[::-1]


def _overlay(ax: Any, root: Any, manifest: StoreManifest, i: int, small: bool = False) -> None:
    from matplotlib.patches import Patch

    tile = manifest.tile
    names = manifest.gt_channels
    m = manifest.sd_margin_px
    gt = np.asarray(root[GT][i])
    sd = np.asarray(root[SD][i])[:, m : m + tile.height_px, m : m + tile.width_px]
    img = paint(gt, np.asarray(sd.any(axis=0), dtype=bool), names)
    ax.imshow(img, extent=(tile.x_min_m, tile.x_max_m, tile.y_min_m, tile.y_max_m), interpolation="nearest")
    ax.annotate("", xy=(12, 0), xytext=(-6, 0), arrowprops={"arrowstyle": "-|>", "color": "lime", "lw": 2})
    ax.plot(0, 0, "o", color="lime", ms=4)
    ax.set_xticks(np.arange(math.ceil(tile.x_min_m / 50) * 50, tile.x_max_m + 1, 50))
    ax.set_yticks([tile.y_min_m, 0, tile.y_max_m])
    ax.tick_params(labelsize=6 if small else 8)
    ax.grid(axis="x", color="0.35", lw=0.5, alpha=0.6)
    x, y, yaw = (float(v) for v in root[POSE][i])
    token = str(root[SAMPLE_TOKEN][i])
    city = str(root[CITY][i])
    ax.set_title(
        f"{token[:16]}  {city}  pose ({x:.1f}, {y:.1f}) m, {math.degrees(yaw):.1f} deg",
        fontsize=7 if small else 9,
    )
    if not small:
        ax.set_xlabel("ego x [m] (forward); ticks every 50 m = the evaluation's distance bands", fontsize=8)
        ax.set_ylabel("ego y [m] (left)", fontsize=8)
        handles = [
            Patch(facecolor=GT_COLOURS[n], edgecolor="0.3", label=n) for n in PAINT_ORDER if n in names
        ]
        handles.append(Patch(color=SD_COLOUR, label="SD road (OSM)"))
        ax.legend(
            handles=handles,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.28),
            ncol=len(handles),
            fontsize=7,
            frameon=False,
        )


def draw_all(root: Any, manifest: StoreManifest, out: Path, picks: list[int]) -> list[Path]:
    """Overlays of the ``picks`` samples (``samples/sample_<index>.png``), a contact sheet, the overviews."""
    import matplotlib

    matplotlib.use("Agg")
    (out / "samples").mkdir(parents=True, exist_ok=True)
    written = [p for i in picks if (p := _sample_png(root, manifest, i, out / "samples")) is not None]
    if picks:
        written.append(_contact_sheet(root, manifest, picks, out / "contact_sheet.png"))
    written.extend(_city_overviews(manifest, out))
    return written


def _aspect(tile: TileSpec) -> float:
    return (tile.x_max_m - tile.x_min_m) / (tile.y_max_m - tile.y_min_m)


def _sample_png(root: Any, manifest: StoreManifest, i: int, folder: Path) -> Path | None:
    """``folder/sample_<i>.png``; None when the sample cannot be read (the checks report it)."""
    import matplotlib.pyplot as plt

    try:
        fig, ax = plt.subplots(figsize=(12, 12 / _aspect(manifest.tile) + 1.6))
        _overlay(ax, root, manifest, i)
        fig.text(0.01, 0.01, ORIENTATION, fontsize=7)
        fig.tight_layout()
        path = folder / f"sample_{i:06d}.png"
        fig.savefig(path, dpi=100)
        return path
    except Exception:  # noqa: BLE001 - an unreadable sample is reported by the checks, not drawn
        return None
    finally:
        plt.close("all")


def _store_name(root: Any) -> str:
    """The store's folder name (``train.zarr``), for a local folder or an object-store URL."""
    store = getattr(root, "store", None)
    where = getattr(store, "root", None) or getattr(store, "path", None)
    return Path(str(where)).name if where else "the store"


def _contact_sheet(root: Any, manifest: StoreManifest, picks: list[int], path: Path) -> Path:
    """The ``picks`` samples side by side, two per row."""
    import matplotlib.pyplot as plt

    cols = 2
    rows = math.ceil(len(picks) / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(16, rows * (8 / _aspect(manifest.tile) + 0.7)), squeeze=False
    )
    for k, ax in enumerate(axes.ravel()):
        if k < len(picks):
            try:
                _overlay(ax, root, manifest, picks[k], small=True)
            except Exception:  # noqa: BLE001
                ax.set_title(f"sample {picks[k]}: unreadable", fontsize=7)
        else:
            ax.axis("off")
    fig.suptitle(
        f"{len(picks)} samples of {_store_name(root)}: "
        f"GT grey/blue/white/yellow, SD road red; {ORIENTATION}",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _city_overviews(manifest: StoreManifest, out: Path) -> list[Path]:
    """OSM roads over the HD map's road surface before and after the refinement, per city.

    With a local correction in the record, also its field and the residual per cell
    (``local_field_<city>.png``, :func:`sdprep.align.figures.draw_local_field`).

    Needs the store's sources (dataroot, align folder); a city whose HD map or skeleton cannot be
    read there (sources moved) gets no overview, its metrics stand.
    """
    if not manifest.dataroot or not manifest.align_dir:
        return []
    adapter = get_adapter(manifest.dataset)
    written = []
    for city, rec in manifest.alignments.items():
        try:
            surface = adapter.road_surface(Path(manifest.dataroot), city)
            skel = read_skeleton(Path(manifest.align_dir) / rec.skeleton)
        except Exception:  # noqa: BLE001 - sources moved: the overview is skipped, the metrics stand
            continue
        path = out / f"overview_{city}.png"
        _draw_overview(rec, surface, skel.ways.geometry, path)
        written.append(path)
        if rec.local is not None:  # where the local correction is large and the residual stays high
            written.append(draw_local_field(rec, surface, skel, out / f"local_field_{city}.png"))
    return written


def _residual_words(r: ResidualStats) -> str:
    if r.median is None or r.p90 is None:
        return "n/a"
    return f"median {r.median:.2f} m, p90 {r.p90:.2f} m (n {r.n})"


def _draw_overview(
    rec: AlignmentRecord, surface: RoadSurface, after: NDArray[np.object_], path: Path
) -> None:
    """One city's overview: ``surface`` grey, the skeleton ``after`` (map frame) blue, before red."""
    import matplotlib.pyplot as plt
    import shapely

    before = rec.refinement.inverse().apply_to_geometry(after)
    fig, ax = plt.subplots(figsize=(11, 9))
    for poly in surface.polygons:
        ax.fill(*poly.exterior.xy, color="0.8", lw=0)
    for geoms, colour, label in (
        (before, "tab:red", "OSM before refinement"),
        (after, "tab:blue", "OSM after refinement (in the store)"),
    ):
        for k, g in enumerate(shapely.get_parts(np.asarray(geoms, dtype=object))):
            ax.plot(*g.xy, color=colour, lw=0.9, label=label if k == 0 else None)
    b = surface.bounds
    ax.set_xlim(b[0] - 50, b[2] + 50)
    ax.set_ylim(b[1] - 50, b[3] + 50)
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(
        f"{rec.city}: OSM road skeleton over the HD road surface (grey), map frame, north up\n"
        f"method {rec.method}, k = {rec.projection_k:.5f}; residual to the road centre before: "
        f"{_residual_words(rec.residual_before_m)}; after: {_residual_words(rec.residual_after_m)}",
        fontsize=9,
    )
    ax.set_xlabel("map x [m]")
    ax.set_ylabel("map y [m]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
