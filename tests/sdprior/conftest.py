"""1,000 samples of a generated city for the corruption suite's measurements, built in a second.

The streets are the generator's (:func:`sdprep.synthetic.network.make_city_network`, the network of
the demo world) repeated over 50 x 50 districts of 300 m, so that the suite's city-level draws (one per way)
run over ~17,500 ways (~10 in each tile), not the demo world's seven; the samples are 1,000 ego
poses on its roads, and
their polylines are what ``rasterize`` stores: the ways clipped to the SD tile in the ego frame
(:class:`sdprep.raster.vectors.SdVectorizer`), no store written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from sdprep.frames.tile import TileSpec
from sdprep.osm.classes import ROAD_CLASSES
from sdprep.raster.vectors import SdVectorizer, WayTable
from sdprep.sdprior import SdPolylines
from sdprep.synthetic.network import make_city_network

N_SAMPLES = 1000
SD_MARGIN_PX = 10


@dataclass
class CitySamples:
    """The samples: clean polylines, tokens, poses (map frame) and the SD tile they are clipped to."""

    city: str
    tile: TileSpec
    clean: list[SdPolylines]
    tokens: list[str]
    poses: np.ndarray  # (N, 3)
    n_ways: int


@pytest.fixture(scope="session")
def city_samples() -> CitySamples:
    rng = np.random.default_rng(11)
    net = make_city_network((0.0, 0.0), rng, blocks=(50, 50), size_m=300.0)
    roads = [r for r in net.roads if r.in_osm]
    ways = WayTable.from_skeleton(
        np.array([r.line for r in roads], dtype=object),
        [ROAD_CLASSES[r.highway] for r in roads],
        np.arange(1, len(roads) + 1, dtype=np.int64) * 7919,  # sparse ids, as OSM's are
        np.array([1 if r.oneway else 0 for r in roads], np.int8),
        np.array([r.lanes for r in roads], np.int16),
    )
    # an ego on a random road, heading along it
    pick = rng.integers(len(roads), size=N_SAMPLES)
    poses = np.zeros((N_SAMPLES, 3))
    for k, r in enumerate(pick):
        c = roads[r].centreline
        v = int(rng.integers(1, len(c) - 1))
        d = c[v + 1] - c[v]
        poses[k] = (c[v, 0], c[v, 1], np.arctan2(d[1], d[0]))
    tile = TileSpec().with_margin(SD_MARGIN_PX)
    shard = SdVectorizer(tile, ways).shard(poses)
    clean = [SdPolylines.from_shard(shard, k) for k in range(N_SAMPLES)]
    tokens = [f"{rng.integers(1 << 62):016x}" for _ in range(N_SAMPLES)]
    return CitySamples("boston-seaport", tile, clean, tokens, poses, len(roads))
