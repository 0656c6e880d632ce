"""The export's own check: a figure per sample, GT vectors by class and the SD prior over its BEV raster.

Each figure shows one info of a written file as a model would be fed it: in grey the SD raster of
the whole SD range (:func:`sdprep.export.sd_prior.sd_raster`, 0.25 m a pixel, 8 m wide lines), the SD
polylines (black), the GT vectors coloured by class, and the point-cloud range (the patch) as a box.
Drawn forward up, right to the right: nuScenes' LiDAR patch frame as is (x right, y forward for
nuScenes' LIDAR_TOP, which is mounted turned -90 degrees about z; a dataroot whose LiDAR calibration
is the identity has x forward), av2's ego frame (x forward, y left) turned so that x points up.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sdprep.atomic import atomic_path
from sdprep.export.sd_prior import sd_raster

#: Colours of the GT classes (MapTRv2's visualisation colours: divider orange, crossing blue,
#: boundary red, centreline green).
CLASS_COLOURS: Final[dict[str, str]] = {
    "divider": "orange",
    "ped_crossing": "blue",
    "boundary": "red",
    "centerline": "green",
}
_RASTER_M_PER_PX: Final[float] = 0.25
_ROAD_WIDTH_M: Final[float] = 8.0


def _display(xy: NDArray[np.float64], dataset: str) -> NDArray[np.float64]:
    """(N, 2) points of the info's frame as (right, forward) for the figure."""
    xy = np.asarray(xy, np.float64)[:, :2]
    if dataset == "av2":  # x forward, y left -> (right = -y, forward = x)
        return np.stack([-xy[:, 1], xy[:, 0]], axis=1)
    return xy


def draw_info(ax: Any, info: dict[str, Any], dataset: str, pc_range: list[float]) -> None:
    """One info's SD raster, SD polylines, GT vectors and patch box on the matplotlib axes ``ax``."""
    sd = info["sd_map"]
    x0, y0, x1, y1 = sd["range_m"]
    hw = (round((y1 - y0) / _RASTER_M_PER_PX), round((x1 - x0) / _RASTER_M_PER_PX))
    raster = sd_raster(sd, [x0, y0, 0.0, x1, y1, 0.0], hw, max(1, round(_ROAD_WIDTH_M / _RASTER_M_PER_PX)))[0]
    if dataset == "av2":  # rows = y (left), cols = x (forward) -> rows = forward (up), cols = right
        image, extent = np.flipud(raster.T)[:, ::-1], (-y1, -y0, x0, x1)
    else:
        image, extent = np.flipud(raster), (x0, x1, y0, y1)
    ax.imshow(image, cmap="Greys", vmin=0, vmax=4, extent=extent, interpolation="nearest")
    for line in sd["polylines"]:
        p = _display(line, dataset)
        ax.plot(p[:, 0], p[:, 1], color="black", lw=0.8, ls="--")
    for name, colour in CLASS_COLOURS.items():
        for k, inst in enumerate(info["annotation"].get(name, [])):
            if len(inst) < 2:
                continue
            p = _display(inst, dataset)
            ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.6, label=name if k == 0 else None)
    px0, py0, px1, py1 = pc_range[0], pc_range[1], pc_range[3], pc_range[4]
    box = _display(np.array([[px0, py0], [px1, py0], [px1, py1], [px0, py1], [px0, py0]]), dataset)
    ax.plot(box[:, 0], box[:, 1], color="grey", lw=0.8)
    ax.plot([0], [0], marker="^", color="black", ms=7)
    ax.set_aspect("equal")
    if dataset == "av2":
        ax.set_xlabel("-y (m): right")
        ax.set_ylabel("x (m): forward")
    else:  # the LiDAR frame's axes are right / forward for LIDAR_TOP's mount (rotated -90 deg about z)
        ax.set_xlabel("x (m): right, for LIDAR_TOP's mount")
        ax.set_ylabel("y (m): forward")
    ax.legend(loc="upper right", fontsize=7)


def write_figures(doc: dict[str, Any], cfg: Any, out: Path) -> list[Path]:
    """``out/<token>.png`` for ``cfg.figure_samples`` infos spread evenly over the file; their paths."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    infos = doc["infos"]
    meta = doc["metadata"]
    n = min(int(cfg.figure_samples), len(infos))
    picks = sorted({round(k * (len(infos) - 1) / max(n - 1, 1)) for k in range(n)}) if n else []
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for i in picks:
        info = infos[i]
        sd = info["sd_map"]
        fig = Figure(figsize=(6, 8))
        ax = fig.add_subplot()
        draw_info(ax, info, meta["dataset"], meta["pc_range"])
        res = sd["residual_m"]
        med = "n/a" if res["median"] is None else f"{res['median']:.2f} m"
        ax.set_title(
            f"{info['token'][:16]}  {sd['city']}\n"
            f"SD ways {len(sd['polylines'])}, alignment residual median {med}",
            fontsize=9,
        )
        fig.text(0.01, 0.005, "grey: SD raster; black dashed: SD polylines; box: the GT patch", fontsize=7)
        path = out / f"{info['token']}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=90, format="png")
        written.append(path)
    return written


__all__ = ["CLASS_COLOURS", "draw_info", "write_figures"]
