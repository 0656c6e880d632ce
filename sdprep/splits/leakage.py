"""Geographic leakage of a train / val pair, and geographically disjoint pairs (docs/splits.md).

Leakage (after Lilja et al., CVPR 2024): per city, the share of val keyframes whose nearest train
keyframe lies within each radius (default 5, 10 and 50 m), from one ``shapely.STRtree`` of the
city's train keyframes (``query_nearest``; the buffer of a disjoint pair is a ``dwithin`` query of the
same kind of tree).

A disjoint pair keeps every unit (nuScenes scene, av2 log) whole and has no val keyframe within
``min_distance_m`` of a train keyframe. Per city: a start unit is drawn (seeded); val grows from it,
unit by unit in the order of their keyframes' distance to the start, until it holds ``val_share``
of the city's keyframes; every other unit with a keyframe within ``min_distance_m`` of a val
keyframe is dropped (the buffer), the rest is train. Of ``tries`` seeded starts the one that drops
the fewest keyframes is kept, so the result depends only on the keyframes and the seed. A city of a
single unit goes to train.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from sdprep.core.samples import KeyframeTable
from sdprep.splits.config import RADII_M


@dataclass(frozen=True)
class CityLeakage:
    """One city's val keyframes and the share of them within each radius of a train keyframe."""

    city: str
    n_train: int
    n_val: int
    within: dict[float, float]  # radius_m -> share of val keyframes
    nearest_median_m: float  # median distance of a val keyframe to the nearest train keyframe


def _nearest_m(train_xy: NDArray[np.float64], val_xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """(V,) distance of each val keyframe to its nearest train keyframe (inf without any)."""
    if not len(train_xy):
        return np.full(len(val_xy), np.inf)
    if not len(val_xy):
        return np.zeros(0)
    tree = shapely.STRtree(shapely.points(train_xy))
    (which, _), dist = tree.query_nearest(shapely.points(val_xy), return_distance=True, all_matches=False)
    out = np.full(len(val_xy), np.inf)
    out[which] = dist
    return out


def _shares(d: NDArray[np.float64], radii: tuple[float, ...]) -> dict[float, float]:
    return {r: float(np.mean(d <= r)) if len(d) else 0.0 for r in radii}


def leakage(
    table: KeyframeTable, train: set[str], val: set[str], radii: tuple[float, ...] = RADII_M
) -> tuple[list[CityLeakage], dict[float, float]]:
    """Per city and over all cities: the share of val keyframes within each radius of a train keyframe.

    ``train`` / ``val``: units (scene names, log ids) or keyframe tokens (a split by samples).
    """
    units = np.asarray(table.unit)
    tokens = np.asarray(table.token)
    cities = np.asarray(table.city)
    is_train = np.isin(units, list(train)) | np.isin(tokens, list(train))
    is_val = np.isin(units, list(val)) | np.isin(tokens, list(val))
    out, all_d = [], []
    for city in sorted(set(cities[is_val].tolist())):
        tr = table.xy_m[is_train & (cities == city)]
        va = table.xy_m[is_val & (cities == city)]
        d = _nearest_m(tr, va)
        all_d.append(d)
        median = float(np.median(d)) if len(d) else float("nan")
        out.append(CityLeakage(city, len(tr), len(va), _shares(d, radii), median))
    d_all = np.concatenate(all_d) if all_d else np.zeros(0)
    return out, _shares(d_all, radii)


@dataclass(frozen=True)
class DisjointSplit:
    """Units of the disjoint pair, the buffer left out, and each city's achieved val share."""

    train: list[str]
    val: list[str]
    dropped: list[str]
    val_share: dict[str, float]  # city -> val keyframes / city keyframes
    dropped_share: dict[str, float]  # city -> dropped keyframes / city keyframes


def disjoint_split(
    table: KeyframeTable, min_distance_m: float, val_share: float, seed: int, tries: int = 16
) -> DisjointSplit:
    """A pair with no val keyframe within ``min_distance_m`` of a train keyframe (module docstring)."""
    units = np.asarray(table.unit)
    cities = np.asarray(table.city)
    train: list[str] = []
    val: list[str] = []
    dropped: list[str] = []
    shares: dict[str, float] = {}
    lost: dict[str, float] = {}
    for c, city in enumerate(sorted(set(cities.tolist()))):
        rows = np.flatnonzero(cities == city)
        names = sorted(set(units[rows].tolist()))
        if len(names) < 2:
            train += names
            shares[city], lost[city] = 0.0, 0.0
            continue
        xy, unit_of = table.xy_m[rows], np.searchsorted(names, units[rows])
        tree = shapely.STRtree(shapely.points(xy))
        rng = np.random.default_rng([seed, c])
        starts = rng.choice(len(names), size=min(tries, len(names)), replace=False)
        best: tuple[int, int, NDArray[np.int64]] | None = None
        for start in starts.tolist():
            assign = _grow(xy, unit_of, len(names), int(start), val_share, min_distance_m, tree)
            n_drop = int(np.sum(assign[unit_of] == 2))
            miss = abs(int(np.sum(assign[unit_of] == 1)) - round(val_share * len(rows)))
            if best is None or (n_drop, miss) < best[:2]:
                best = (n_drop, miss, assign)
        assert best is not None
        assign = best[2]
        for k, name in enumerate(names):
            (train, val, dropped)[int(assign[k])].append(name)
        shares[city] = float(np.mean(assign[unit_of] == 1))
        lost[city] = float(np.mean(assign[unit_of] == 2))
    return DisjointSplit(sorted(train), sorted(val), sorted(dropped), shares, lost)


def _grow(
    xy: NDArray[np.float64],
    unit_of: NDArray[np.int64],
    n_units: int,
    start: int,
    val_share: float,
    min_distance_m: float,
    tree: shapely.STRtree,
) -> NDArray[np.int64]:
    """Per unit 0 (train), 1 (val) or 2 (dropped): val grown from unit ``start`` (module docstring)."""
    centre = xy[unit_of == start].mean(axis=0)
    d = np.hypot(*(xy - centre).T)
    near = np.full(n_units, np.inf)
    np.minimum.at(near, unit_of, d)  # each unit's closest keyframe to the start
    size = np.bincount(unit_of, minlength=n_units)
    target = val_share * len(xy)
    assign = np.zeros(n_units, np.int64)
    taken = 0
    for u in np.argsort(near, kind="stable").tolist():
        if taken >= target or taken + size[u] > len(xy) - 1:
            break
        assign[u] = 1
        taken += int(size[u])
    val_rows = np.flatnonzero(assign[unit_of] == 1)
    # every keyframe within min_distance_m of a val keyframe: its unit cannot be train
    pairs = tree.query(shapely.points(xy[val_rows]), predicate="dwithin", distance=min_distance_m)
    close = np.unique(np.asarray(pairs[1], np.int64))
    blocked = np.unique(unit_of[close])
    assign[blocked[assign[blocked] == 0]] = 2
    return assign


__all__ = ["CityLeakage", "DisjointSplit", "disjoint_split", "leakage"]
