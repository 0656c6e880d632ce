"""A city map of the local correction (docs/align.md), drawn from an alignment record.

Three panels over the area the field was fitted on (the largest one, where the HD map has several):
the field (|d| in colour, arrows at the control points) over the HD road surface and the aligned
skeleton; the median residual per cell after the city-wide similarity; the same after the field.
matplotlib is imported when drawing, and only its object API is used (no pyplot state, no backend
switch), so callers such as ``sdprep verify`` can draw from worker processes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import shapely

from sdprep.align.local import GridField
from sdprep.align.skeleton import Skeleton
from sdprep.core.surface import RoadSurface
from sdprep.errors import ConfigError
from sdprep.records import AlignmentRecord, LocalCorrection


def _view(loc: LocalCorrection) -> tuple[tuple[float, float, float, float], int]:
    """The view (x0, y0, x1, y1) on the largest area of cells with measured points, and how many areas.

    Cells within two cells of each other form an area; the view has one cell of margin.
    """
    from scipy import ndimage  # type: ignore[import-untyped]

    g, cells = loc.grid, loc.cells
    h = g.cell_m
    if not cells.row:
        return (g.x0_m, g.y0_m, g.x0_m + (g.nx - 1) * h, g.y0_m + (g.ny - 1) * h), 0
    rows, cols = np.asarray(cells.row), np.asarray(cells.col)
    occupied = np.zeros((g.ny, g.nx), bool)
    occupied[rows, cols] = True
    labels, n = ndimage.label(ndimage.binary_dilation(occupied, iterations=2))
    own = labels[rows, cols]
    biggest = np.bincount(own, weights=np.asarray(cells.n_points, dtype=float)).argmax()
    r, c = rows[own == biggest], cols[own == biggest]
    box = (
        g.x0_m + (c.min() - 1) * h,
        g.y0_m + (r.min() - 1) * h,
        g.x0_m + (c.max() + 2) * h,
        g.y0_m + (r.max() + 2) * h,
    )
    return box, int(n)


def _background(ax: Any, surface: RoadSurface, skeleton: Skeleton | None) -> None:
    from matplotlib.collections import LineCollection, PolyCollection

    rings = [np.asarray(p.exterior.coords)[:, :2] for p in surface.polygons]
    ax.add_collection(PolyCollection(rings, facecolor="0.85", edgecolor="none", zorder=0))
    if skeleton is not None:
        parts = shapely.get_parts(np.asarray(skeleton.ways.geometry, dtype=object))
        lines = [np.asarray(p.coords)[:, :2] for p in parts]
        ax.add_collection(LineCollection(lines, colors="0.15", linewidths=0.6, zorder=2))


def _field_panel(ax: Any, fig: Any, loc: LocalCorrection, view: tuple[float, float, float, float]) -> None:
    field = GridField.from_record(loc.grid)
    x0, y0, x1, y1 = view
    gx, gy = np.meshgrid(np.linspace(x0, x1, 240), np.linspace(y0, y1, 240))
    mag = np.linalg.norm(field.displacement(np.column_stack([gx.ravel(), gy.ravel()])), axis=1)
    top = max(loc.max_shift_m, 0.1)  # the largest shift of an OSM point; between roads it may saturate
    im = ax.imshow(
        mag.reshape(gx.shape),
        origin="lower",
        extent=(x0, x1, y0, y1),
        cmap="magma_r",
        vmin=0.0,
        vmax=top,
        alpha=0.55,
        zorder=1,
    )
    fig.colorbar(im, ax=ax, shrink=0.8, label="|d|, m")
    cx = field.x0_m + np.arange(field.shape[1]) * field.cell_m
    cy = field.y0_m + np.arange(field.shape[0]) * field.cell_m
    px, py = np.meshgrid(cx, cy)
    show = (np.hypot(field.dx, field.dy) > 0.05) & (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
    # arrows: the longest is 0.9 of a cell
    scale = top / (0.9 * field.cell_m)
    ax.quiver(
        px[show], py[show], field.dx[show], field.dy[show],
        angles="xy", scale_units="xy", scale=scale, color="tab:blue", width=0.004, zorder=3,
    )  # fmt: skip
    verdict = "applied" if loc.accepted else "NOT applied"
    ax.set_title(
        f"field d ({verdict}): cell {loc.grid.cell_m:.0f} m, smoothness {loc.smoothness:g}\n"
        f"|d| max {loc.max_shift_m:.2f} m, median {loc.median_shift_m:.2f} m; "
        f"arrows x{1 / scale:.0f}",
        fontsize=9,
    )


def _cell_panel(ax: Any, fig: Any, loc: LocalCorrection, after: bool, vmax: float) -> None:
    from matplotlib.collections import PolyCollection

    c, h = loc.cells, loc.grid.cell_m
    x = loc.grid.x0_m + np.asarray(c.col, dtype=float) * h
    y = loc.grid.y0_m + np.asarray(c.row, dtype=float) * h
    squares = [np.array([[a, b], [a + h, b], [a + h, b + h], [a, b + h]]) for a, b in zip(x, y, strict=True)]
    values = np.asarray(c.residual_after_m if after else c.residual_before_m, dtype=float)
    coll = PolyCollection(squares, array=values, cmap="viridis", edgecolor="white", linewidths=0.3, zorder=1)
    coll.set_clim(0.0, vmax)
    coll.set_alpha(0.8)
    ax.add_collection(coll)
    fig.colorbar(coll, ax=ax, shrink=0.8, label="median residual per cell, m")
    res = loc.residual_after_m if after else loc.residual_before_m
    held = loc.held_out_local_m if after else loc.held_out_city_wide_m
    med = "n/a" if res.median is None else f"{res.median:.3f} m"
    hmed = "n/a" if held.median is None else f"{held.median:.3f} m"
    label = "after the local field" if after else "after the city-wide similarity"
    ax.set_title(f"residual {label}\nmedian {med} (fitted), {hmed} (held-out)", fontsize=9)


def draw_local_field(
    record: AlignmentRecord, surface: RoadSurface, skeleton: Skeleton | None, path: Path
) -> Path:
    """Write the PNG of ``record``'s local correction over ``surface`` (and ``skeleton``) to ``path``.

    ``skeleton``: the aligned road skeleton to draw (None: roads left out). ConfigError when the
    record has no fitted local field.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    loc = record.local
    if loc is None or loc.grid.nx == 0:
        raise ConfigError(
            f"the alignment record of {record.city} has no fitted local field: run `sdprep align --refine "
            "--correction local`"
        )
    view, areas = _view(loc)
    vmax = max(0.5, float(np.percentile(np.asarray(loc.cells.residual_before_m or (0.0,)), 90)))
    fig = Figure(figsize=(19, 6.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    for k, ax in enumerate(axes):
        _background(ax, surface, skeleton if k == 0 else None)
        if k == 0:
            _field_panel(ax, fig, loc, view)
        else:
            _cell_panel(ax, fig, loc, after=k == 2, vmax=vmax)
        ax.set_xlim(view[0], view[2])
        ax.set_ylim(view[1], view[3])
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x, m (map frame)", fontsize=8)
    where = "" if areas <= 1 else f" (the largest of {areas} areas with HD map)"
    fig.suptitle(f"{record.city} ({record.dataset}){where}: local correction, {loc.reason}", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


__all__ = ["draw_local_field"]
