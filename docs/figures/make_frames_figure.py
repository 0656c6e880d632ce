"""Draws docs/figures/frames_boston.png: why Boston needs k = 1.35282 (python docs/figures/<this file>)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sdprep.frames import NUSCENES_CITIES, nuscenes_city, projection_for
from sdprep.frames.cities import AV2_CITY_CODES, NuScenesCity, av2_city
from sdprep.frames.projection import wgs84_to_mercator_offset

OUT = Path(__file__).with_name("frames_boston.png")


def main() -> None:
    city = nuscenes_city("boston")
    fig, (ax, ax_k, ax_err) = plt.subplots(1, 3, figsize=(17, 5.6), gridspec_kw={"width_ratios": [1.5, 1, 1]})
    draw_map_frame_in_mercator(ax, city)
    draw_k_by_latitude(ax_k)
    draw_paper_k_error(ax_err, city)
    fig.tight_layout()
    fig.savefig(OUT, dpi=110)
    print(OUT)


def draw_map_frame_in_mercator(ax: plt.Axes, city: NuScenesCity) -> None:
    """Left: the map frame's 500 m grid, drawn where it lies in EPSG:3857 metres (relative to the origin)."""
    proj = projection_for(city, "mercator")
    w, h = city.extent_m
    for x in np.arange(0, w + 1, 500):
        lat, lon = proj.map_to_wgs84(np.column_stack([np.full(2, x), [0, h]]))
        m = wgs84_to_mercator_offset(lat, lon, city.origin_lat, city.origin_lon)
        ax.plot(m[:, 0], m[:, 1], color="tab:blue", lw=0.8)
    for y in np.arange(0, h + 1, 500):
        lat, lon = proj.map_to_wgs84(np.column_stack([[0, w], np.full(2, y)]))
        m = wgs84_to_mercator_offset(lat, lon, city.origin_lat, city.origin_lon)
        ax.plot(m[:, 0], m[:, 1], color="tab:blue", lw=0.8)
    edge = np.array([[0, 0], [w, 0], [w, h], [0, h], [0, 0]], dtype=float)
    lat, lon = proj.map_to_wgs84(edge)
    m = wgs84_to_mercator_offset(lat, lon, city.origin_lat, city.origin_lon)
    ax.plot(m[:, 0], m[:, 1], color="tab:blue", lw=2)
    ax.plot(
        [],
        [],
        color="tab:blue",
        label=f"map frame, 500 m grid (true metres), as it lies in 3857: k = {proj.scale:.5f}",
    )
    naive = np.array([[0, 0], [w, 0], [w, h], [0, h], [0, 0]])
    ax.plot(
        naive[:, 0],
        naive[:, 1],
        "--",
        color="tab:red",
        lw=2,
        label="naive k = 1: map canvas taken as 3857 metres",
    )
    corner = np.array([w, h])
    ax.annotate(
        "", xy=corner * proj.scale, xytext=corner, arrowprops={"arrowstyle": "->", "color": "tab:red"}
    )
    err = np.linalg.norm(corner * (proj.scale - 1))
    ax.text(corner[0] * 1.02, corner[1] * 1.12, f"far corner:\n{err:.0f} m off with k = 1", color="tab:red")
    ax.set_aspect("equal")
    ax.set_xlabel("EPSG:3857 x - x(origin) [m]")
    ax.set_ylabel("EPSG:3857 y - y(origin) [m]")
    ax.set_title("boston-seaport: the map frame inside Web-Mercator")
    ax.legend(loc="lower right", fontsize=8, framealpha=0.95)
    ax.grid(alpha=0.2)


def draw_k_by_latitude(ax_k: plt.Axes) -> None:
    """Middle: k = 1/cos(lat) and the cities."""
    lat = np.linspace(0, 60, 200)
    ax_k.plot(lat, 1 / np.cos(np.radians(lat)), color="k", lw=1)
    for c in NUSCENES_CITIES:
        ax_k.plot(c.origin_lat, c.mercator_scale, "o", color="tab:blue")
    ax_k.annotate(
        f"Boston {nuscenes_city('boston').mercator_scale:.5f}\n(paper: 1.35)",
        (42.34, 1.3528),
        xytext=(18, 1.55),
        arrowprops={"arrowstyle": "->"},
    )
    ax_k.annotate(
        "Singapore 1.00025\n(paper: 1.0)", (1.29, 1.00025), xytext=(5, 1.25), arrowprops={"arrowstyle": "->"}
    )
    for code in AV2_CITY_CODES:
        a = av2_city(code)
        k = 1 / math.cos(math.radians(a.origin_lat))
        ax_k.plot(a.origin_lat, k, "s", color="tab:orange", ms=5)
        ax_k.text(a.origin_lat + 0.6, k - 0.03, code, fontsize=7, color="tab:orange")
    ax_k.set_xlabel("latitude [deg]")
    ax_k.set_ylabel("k = 1 / cos(lat)")
    ax_k.set_title("EPSG:3857 stretch; nuScenes (blue), av2 (orange, UTM: no k)")
    ax_k.grid(alpha=0.3)


def draw_paper_k_error(ax_err: plt.Axes, city: NuScenesCity) -> None:
    """Right: what the paper's rounded constant costs in Boston, by distance from the origin."""
    w, h = city.extent_m
    d = np.linspace(0, math.hypot(w, h), 100)
    ax_err.plot(d, d * (city.mercator_scale / city.paper_scale - 1), color="tab:green")
    far = math.hypot(w, h)
    ax_err.annotate(
        f"far corner ({far:.0f} m): {far * (city.mercator_scale / 1.35 - 1):.1f} m",
        (far, far * (city.mercator_scale / 1.35 - 1)),
        xytext=(600, 6.5),
        arrowprops={"arrowstyle": "->"},
    )
    ax_err.set_xlabel("distance from the map origin [m]")
    ax_err.set_ylabel("position error [m]")
    ax_err.set_title("'paper' (k = 1.35) vs 'mercator' (k = 1.35282), Boston")
    ax_err.grid(alpha=0.3)


if __name__ == "__main__":
    main()
