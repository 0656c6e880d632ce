"""Draws docs/figures/align_refine.png: OSM over the HD road surface before and after `--refine`."""

from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import shapely

from sdprep.align import read_skeleton
from sdprep.align.pipeline import AlignResult, to_map_frame
from sdprep.datasets import get_adapter
from sdprep.frames import projection_for
from sdprep.osm import read_road_ways
from sdprep.records import AlignmentRecord
from sdprep.synthetic import Misalignment, World, WorldConfig
from sdprep.synthetic.prepare import build_and_prepare

OUT = Path(__file__).with_name("align_refine.png")
# 2 scenes x 2 keyframes (the figure shows the map, not the drives); OSM off by 8 / -5 m, 0.6 deg
WORLD = WorldConfig(
    seed=2, n_scenes=2, keyframes_per_scene=2, image_width_px=64, misalignment=Misalignment(8.0, -5.0, 0.6)
)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        world, prepared = build_and_prepare(WORLD, Path(tmp), ())  # align --refine only
        fig = draw_alignment(world, prepared.alignment)
    fig.savefig(OUT, dpi=100)
    print(OUT)


def draw_alignment(world: World, result: AlignResult) -> plt.Figure:
    """The whole world and two zooms on a junction: HD surface, OSM as projected, OSM after --refine."""
    adapter = get_adapter(str(world.truth["dataset"]))
    city = adapter.city(world.city)
    ways, _ = read_road_ways(world.osm_paths[-1])
    before = to_map_frame(ways.geometry, projection_for(city))
    after = read_skeleton(result.skeleton_path).ways.geometry
    surface = adapter.road_surface(world.dataroot, city.name)
    fig, axes = plt.subplots(1, 3, figsize=(18, 6.5), gridspec_kw={"width_ratios": [1.4, 1, 1]})
    junction = shapely.get_coordinates(shapely.centroid(shapely.union_all(list(surface.junctions)[:1])))[0]
    for k, ax in enumerate(axes):
        for poly in surface.polygons:
            ax.fill(*poly.exterior.xy, color="0.82", lw=0)
        for geom, colour, label in (
            (before, "tab:red", "OSM, mercator projection only"),
            (after, "tab:blue", "OSM after --refine"),
        ):
            first = True
            for g in shapely.get_parts(geom):
                ax.plot(*g.xy, color=colour, lw=1.4 if k else 0.9, label=label if first else None)
                first = False
        ax.set_aspect("equal")
        if k:
            half = 45 if k == 1 else 20
            ax.set_xlim(junction[0] - half, junction[0] + half)
            ax.set_ylim(junction[1] - half, junction[1] + half)
            ax.set_title(f"zoom: {2 * half} m around a junction")
        else:
            b = shapely.total_bounds(after)
            ax.set_xlim(b[0] + 60, b[2] - 60)
            ax.set_ylim(b[1] + 60, b[3] - 60)
            ax.legend(loc="lower left", fontsize=9)
            ax.set_title(f"HD road surface (grey) of a generated {city.name} world")
        ax.set_xlabel("map x [m]")
    fig.suptitle(caption(result.record), fontsize=10)
    fig.tight_layout()
    return fig


def caption(record: AlignmentRecord) -> str:
    """What was injected, what --refine found, and the residuals before and after."""
    m, ref = WORLD.misalignment, record.refinement
    rb, ra = record.residual_before_m, record.residual_after_m
    return (
        f"injected {m.dx_m:.1f} / {m.dy_m:.1f} m, {m.yaw_deg:.1f} deg; found dx {ref.dx_m:+.2f} m, "
        f"dy {ref.dy_m:+.2f} m, yaw {ref.yaw_deg:+.3f} deg, scale {ref.scale:.5f}.  Residual to the road "
        f"centre: median {rb.median:.2f} m, p90 {rb.p90:.2f} m before -> median {ra.median:.3f} m, "
        f"p90 {ra.p90:.3f} m after (n = {ra.n})"
    )


if __name__ == "__main__":
    main()
