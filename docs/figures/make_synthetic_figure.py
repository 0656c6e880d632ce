"""Draws docs/figures/synthetic_world.png: a world's HD map, its OSM extract and one keyframe's cameras.

Run: python docs/figures/make_synthetic_figure.py   (builds a small world in a temporary folder)
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import cv2
import matplotlib.pyplot as plt
import numpy as np
import osmium

from sdprep.frames import nuscenes_city, projection_for
from sdprep.synthetic import Misalignment, World, WorldConfig, build_world

OUT = Path(__file__).with_name("synthetic_world.png")
CAMS = ("CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT")
OSM_CLASSES_DRAWN = {"primary", "secondary", "tertiary", "residential", "service"}


def main() -> None:
    from nuscenes.map_expansion.map_api import NuScenesMap
    from nuscenes.nuscenes import NuScenes

    with tempfile.TemporaryDirectory() as tmp:
        world = build_world(
            WorldConfig(
                seed=0, n_scenes=4, keyframes_per_scene=12, misalignment=Misalignment(6.0, -4.0, 0.5, 1.0)
            ),
            Path(tmp) / "w",
        )
        nmap = NuScenesMap(dataroot=str(world.dataroot), map_name=world.city)
        nusc = NuScenes("v1.0-mini", str(world.dataroot), verbose=False)
        fig = plt.figure(figsize=(14, 12))
        ax = fig.add_axes([0.05, 0.40, 0.55, 0.57])
        draw_hd_map(ax, nmap)
        draw_osm(ax, world)
        sample = draw_keyframes(ax, nusc, shown=18)
        ax.fill([], [], color="0.80", label="drivable area (HD map)")
        ax.fill([], [], color="#f3c98b", label="junction road segments")
        ax.set_aspect("equal")
        ax.set_title(f"{world.city} synthetic world; OSM misaligned by 7.2 m / 0.5 deg")
        ax.set_xlabel("map x (east) [m]")
        ax.set_ylabel("map y (north) [m]")
        ax.legend(loc="lower left", fontsize=8, framealpha=0.95)
        draw_road_list(fig, world)
        draw_cameras(fig, nusc, sample)
        fig.savefig(OUT, dpi=100)
    print(OUT)


def draw_hd_map(ax: plt.Axes, nmap: Any) -> None:
    """Drivable area (grey, holes white), junction road segments, lane and road dividers."""
    for area in nmap.drivable_area:  # the devkit's map records, not sdprep's
        for tok in area["polygon_tokens"]:
            poly = nmap.extract_polygon(tok)
            ax.fill(*poly.exterior.xy, color="0.80", lw=0)
            for ring in poly.interiors:
                ax.fill(*ring.xy, color="white", lw=0)
    for segment in nmap.road_segment:
        if segment["is_intersection"]:
            ax.fill(*nmap.extract_polygon(segment["polygon_token"]).exterior.xy, color="#f3c98b", lw=0)
    for layer, colour in (("lane_divider", "white"), ("road_divider", "#e0b000")):
        for line in getattr(nmap, layer):
            ax.plot(*nmap.extract_line(line["line_token"]).xy, color=colour, lw=0.8)


def draw_osm(ax: plt.Axes, world: World) -> None:
    """The OSM extract's road ways, placed by the mercator projection alone (still misaligned)."""
    proj = projection_for(nuscenes_city(world.city))
    first = True
    for way in osmium.FileProcessor(str(world.osm_paths[0])).with_locations():
        if not way.is_way() or way.tags.get("highway") not in OSM_CLASSES_DRAWN:
            continue
        ll = np.array([(n.lat, n.lon) for n in way.nodes])
        xy = proj.wgs84_to_map(ll[:, 0], ll[:, 1])
        ax.plot(
            xy[:, 0],
            xy[:, 1],
            color="tab:red",
            lw=1.0,
            label="OSM road ways (mercator, before refinement)" if first else None,
        )
        first = False


def draw_keyframes(ax: plt.Axes, nusc: Any, shown: int) -> dict[str, Any]:
    """Every keyframe's ego position, the ``shown``-th starred; returns that sample."""

    def ego_pose(sample: dict[str, Any]) -> dict[str, Any]:
        return nusc.get("ego_pose", nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["ego_pose_token"])

    poses = np.array([ego_pose(s)["translation"][:2] for s in nusc.sample])
    ax.plot(poses[:, 0], poses[:, 1], ".", color="tab:blue", ms=4, label="ego keyframes")
    sample = nusc.sample[shown]
    star = ego_pose(sample)["translation"][:2]
    ax.plot(*star, "*", color="tab:purple", ms=16, label="keyframe shown below")
    return sample


def draw_road_list(fig: plt.Figure, world: World) -> None:
    """The world's roads (class, lanes, which map has them) and the OSM ways the importer must ignore."""
    truth = world.truth
    ax_t = fig.add_axes([0.63, 0.5, 0.36, 0.42])
    ax_t.axis("off")
    lines = [
        f"{r['name']}: {r['highway']}, {r['lanes']} lanes{' one-way' if r['oneway'] else ''}"
        f"{'' if r['in_hd_map'] else '  [OSM only]'}{'' if r['in_osm'] else '  [HD map only]'}"
        for r in truth["roads"]
    ]
    ignored = ", ".join(f"{k} x{v}" for k, v in truth["osm_counts"]["ignored_ways"].items())
    ax_t.text(
        0,
        1,
        "Roads\n"
        + "\n".join(lines)
        + "\n\nOSM ways the importer must ignore:\n"
        + "\n".join(ignored[i : i + 60] for i in range(0, len(ignored), 60)),
        va="top",
        fontsize=9,
        family="monospace",
    )


def draw_cameras(fig: plt.Figure, nusc: Any, sample: dict[str, Any]) -> None:
    """The sample's six camera images, front row above back row."""
    for k, channel in enumerate(CAMS):
        sd = nusc.get("sample_data", sample["data"][channel])
        img = cv2.cvtColor(cv2.imread(nusc.get_sample_data_path(sd["token"])), cv2.COLOR_BGR2RGB)
        a = fig.add_axes([0.02 + (k % 3) * 0.33, 0.02 + (1 - k // 3) * 0.175, 0.32, 0.16])
        a.imshow(img)
        a.set_title(channel, fontsize=8, pad=2)
        a.axis("off")


if __name__ == "__main__":
    main()
