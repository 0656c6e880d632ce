"""Draws docs/figures/align_refine.png: OSM over the HD road surface before and after `--refine`."""

from __future__ import annotations

import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import shapely

from sdprep.align import AlignConfig, align_city, read_skeleton
from sdprep.align.pipeline import load_surface, to_map_frame
from sdprep.frames import nuscenes_city, projection_for
from sdprep.osm import read_road_ways
from sdprep.synthetic import Misalignment, WorldConfig, build_world

OUT = Path(__file__).with_name("align_refine.png")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        world = build_world(
            WorldConfig(
                seed=2,
                n_scenes=2,
                keyframes_per_scene=2,
                image_width_px=64,
                misalignment=Misalignment(8.0, -5.0, 0.6),
            ),
            Path(tmp) / "w",
        )
        result = align_city(
            AlignConfig(
                dataset="nuscenes",
                city=world.city,
                dataroot=world.dataroot,
                osm=world.osm_paths[-1],
                out=Path(tmp) / "align",
                refine=True,
            )
        )
        city = nuscenes_city(world.city)
        ways, _ = read_road_ways(world.osm_paths[-1])
        before = to_map_frame(ways.geometry, projection_for(city))
        after = read_skeleton(result.skeleton_path).ways.geometry
        surface = load_surface(city, world.dataroot)
        rec = result.record
        fig, axes = plt.subplots(1, 3, figsize=(18, 6.5), gridspec_kw={"width_ratios": [1.4, 1, 1]})
        junction = shapely.get_coordinates(shapely.centroid(shapely.union_all(list(surface.junctions)[:1])))[
            0
        ]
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
                ax.set_title("HD road surface (grey) of a generated boston-seaport world")
            ax.set_xlabel("map x [m]")
        rb, ra, ref = rec["residual_before_m"], rec["residual_after_m"], rec["refinement"]
        fig.suptitle(
            f"injected 8.0 / -5.0 m, 0.6 deg; found dx {ref['dx_m']:+.2f} m, dy {ref['dy_m']:+.2f} m, "
            f"yaw {ref['yaw_deg']:+.3f} deg, scale {ref['scale']:.5f}.  Residual to the road centre: "
            f"median {rb['median']:.2f} m, p90 {rb['p90']:.2f} m before -> median {ra['median']:.3f} m, "
            f"p90 {ra['p90']:.3f} m after (n = {ra['n']})",
            fontsize=10,
        )
        fig.tight_layout()
        fig.savefig(OUT, dpi=100)
    print(OUT)


if __name__ == "__main__":
    main()
