"""Benchmark: OSM import speed and peak memory on a generated extract of >= 1e6 nodes (make bench).

Compares, in one run, sdprep's importer (location index in C++, way-only Python pass, WKB +
vectorised shapely) with the naive pyosmium pattern (a Python ``node()`` callback building a dict of
coordinates, then Python coordinate lists per way). Each runs in a fresh subprocess so that its
peak RSS is its own.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def make_extract(path: Path, n_ways: int = 4000, nodes_per_way: int = 250) -> int:
    """A PBF street grid: ``n_ways`` highway ways (every 5th a footway) of ``nodes_per_way`` nodes."""
    import random

    import osmium

    rnd = random.Random(0)
    nid = 0
    with osmium.SimpleWriter(str(path)) as w:
        ways = []
        for k in range(n_ways):
            ids = []
            for i in range(nodes_per_way):
                nid += 1
                lat = 42.30 + (k // 100) * 0.001 + i * 1e-5 if k % 2 else 42.30 + i * 1e-5
                lon = -71.10 + (k % 100) * 0.001 + rnd.uniform(-3e-6, 3e-6)  # ~0.3 m of tracing noise
                w.add_node(osmium.osm.mutable.Node(id=nid, location=(lon, lat)))
                ids.append(nid)
            tags = {"highway": "footway" if k % 5 == 0 else "residential", "name": f"Street {k}"}
            ways.append((k + 1, ids, tags))
        for wid, ids, tags in ways:
            w.add_way(osmium.osm.mutable.Way(id=wid, nodes=ids, tags=tags))
    return nid


NAIVE = """
import sys, time, json, resource, osmium, shapely
class H(osmium.SimpleHandler):
    def __init__(self):
        super().__init__(); self.loc = {}; self.lines = []
    def node(self, n):
        self.loc[n.id] = (n.location.lon, n.location.lat)
    def way(self, w):
        if w.tags.get("highway") in ("residential", "primary", "secondary", "tertiary", "service"):
            self.lines.append(shapely.LineString([self.loc[n.ref] for n in w.nodes]))
t = time.perf_counter(); h = H(); h.apply_file(sys.argv[1]); dt = time.perf_counter() - t
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"seconds": dt, "kept": len(h.lines), "rss_mb": rss}))
"""

SDPREP = """
import sys, time, json, resource
from sdprep.osm import read_road_ways
t = time.perf_counter(); ways, stats = read_road_ways(sys.argv[1]); dt = time.perf_counter() - t
print(json.dumps({"seconds": dt, "kept": len(ways), "ways_read": stats.ways_read,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

BASE = """
import json, resource, osmium, shapely
from sdprep.osm import read_road_ways
print(json.dumps({"rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run(code: str, path: Path) -> dict[str, float]:
    """Run ``code`` on ``path`` in a fresh interpreter; its last stdout line is JSON."""
    out = subprocess.run([sys.executable, "-c", code, str(path)], check=True, capture_output=True, text=True)
    doc: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return doc


def main() -> None:
    """Generate the extract, time both importers, print the table."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "grid.osm.pbf"
        t = time.perf_counter()
        n_nodes = make_extract(path)
        print(
            f"generated {path.name}: {n_nodes:,} nodes, 4,000 ways, {path.stat().st_size / 1e6:.1f} MB "
            f"in {time.perf_counter() - t:.1f} s"
        )
        base = run(BASE, path)["rss_mb"]
        ours = run(SDPREP, path)
        naive = run(NAIVE, path)
        assert ours["kept"] == naive["kept"], (ours, naive)
        print(f"{'importer':<28}{'seconds':>9}{'ways/s':>11}{'nodes/s':>13}{'peak RSS MB':>13}")
        for name, r in (("sdprep read_road_ways", ours), ("naive node() callback", naive)):
            print(
                f"{name:<28}{r['seconds']:>9.2f}{4000 / r['seconds']:>11,.0f}{n_nodes / r['seconds']:>13,.0f}"
                f"{r['rss_mb']:>13.0f}"
            )
        print(
            f"(interpreter + imports: {base:.0f} MB)  speed-up {naive['seconds'] / ours['seconds']:.1f}x, "
            f"kept {ours['kept']} road ways of {ours['ways_read']:.0f}"
        )
    print(f"bench process peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
