"""Full-size benchmark (make bench-scale; not part of the test suite): every stage at the real sizes.

Inputs (sdprep.synthetic.scale): the four nuScenes maps at their real extents, v1.0-trainval tables
of 850 scenes x 41 keyframes (34,850 samples; LIDAR_TOP and six camera keyframe rows each, the
images not written) with 70 LIDAR_TOP sweeps per keyframe (2.6 M sample_data and ego_pose rows, as
the real tables hold), one OSM PBF of the five cities' streets plus 10 M far-away nodes, and an av2
Pittsburgh of 700 logs.

Each stage runs in its own interpreter (``--stage``) so that its peak RSS is its own; a sampler
thread there records the peak RSS of that process and of each of its children (the rasterize
helper, the DataLoader workers) and ``ru_maxrss`` gives the exact peak of the stage's own process.
Stages: OSM import (whole PBF), align (each city, ``--refine``), sample loading (the adapter on the
full tables), rasterize with ``--workers 2`` at a quarter, half and all of the scenes (split files
over the same tables, so that only the sample count changes), verify, and one Dataset epoch
(StoreDataset + make_loader, 2 workers). GT only on the full-size maps (part ``devkit``): the
devkit's get_map_mask against sdprep's renderer on 50 samples of each city, ms per sample and IoU,
and the same on 200 poses of a map in the real schema that another project wrote from real streets
(where ../shared/data holds it; 1.4 x 0.9 km, 28k vertices): a map sdprep did not generate.
The per-sample cost on one core (part ``serial``) is measured from serial rasterize runs of a
quarter and of all the samples (best of two each): the difference of their wall times over the
difference of their sample counts, so that start-up cancels; it is then set against the devkit's
GT-only cost. Part ``real`` measures it the same way on a map sdprep did not generate: the
real-schema map as boston-seaport, with 850 x 41 keyframes driven along its divider lines (no SD:
there is no OSM of its frame), against the devkit on that map. Part ``vectors``: rasterize of all
samples (--workers 2) with and without the per-sample SD polylines, alternated, best of two each:
what the polylines add to the run's wall time, its render phase and the store's bytes.

    python bench/bench_scale.py [--workdir DIR] [--scenes 850] [--sweeps 70] [--padding-nodes 10000000]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SIZES = ("quarter", "half", "all")


class PeakSampler:
    """Peak RSS (MB) of this process and of each descendant, sampled every ``period_s``."""

    def __init__(self, period_s: float = 0.1) -> None:
        import psutil

        self._me = psutil.Process()
        self.peaks: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True)

    def _run(self, period_s: float) -> None:
        import psutil

        while not self._stop.is_set():
            for p in [self._me, *self._me.children(recursive=True)]:
                try:
                    rss = p.memory_info().rss / 2**20
                    name = "self" if p.pid == self._me.pid else f"child {p.pid}"
                except psutil.Error:
                    continue
                if rss > self.peaks.get(p.pid, ("", 0.0))[1]:
                    self.peaks[p.pid] = (name, rss)
            self._stop.wait(period_s)

    def __enter__(self) -> PeakSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def children_mb(self) -> list[float]:
        """Peak RSS of every child seen, largest first."""
        return sorted((mb for name, mb in self.peaks.values() if name != "self"), reverse=True)


def _measure(fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    with PeakSampler() as sampler:
        t = time.perf_counter()
        out = fn()
        out["wall_s"] = time.perf_counter() - t
    out["rss_self_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out["rss_children_mb"] = [round(mb) for mb in sampler.children_mb()]
    out["rss_children_max_mb"] = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return out


# ---- stages (run in a fresh interpreter each) ----------------------------------------------------


def stage_generate(a: dict[str, Any]) -> dict[str, Any]:
    """Write the inputs; returns their sizes."""
    from sdprep.synthetic.scale import ScaleConfig, build_scale_inputs

    cfg = ScaleConfig(
        n_scenes=a["scenes"],
        keyframes_per_scene=a["keyframes_per_scene"],
        sweeps_per_keyframe=a["sweeps"],
        osm_padding_nodes=a["padding_nodes"],
        av2_logs=a["av2_logs"],
    )
    inp = build_scale_inputs(cfg, Path(a["workdir"]) / "inputs")
    return {
        "keyframes": inp.n_keyframes,
        "sample_data_rows": inp.n_sample_data,
        "osm_nodes": inp.osm_nodes,
        "osm_mb": inp.osm_pbf.stat().st_size / 1e6,
        "av2_logs": inp.av2_logs,
    }


def stage_import(a: dict[str, Any]) -> dict[str, Any]:
    """Sdprep's OSM importer over the whole PBF (no bbox)."""
    from sdprep.osm import read_road_ways

    ways, stats = read_road_ways(Path(a["pbf"]))
    return {"kept": len(ways), "ways_read": stats.ways_read}


def stage_align(a: dict[str, Any]) -> dict[str, Any]:
    """``sdprep align --refine`` of one city from the big PBF."""
    from sdprep.align.config import AlignConfig
    from sdprep.align.pipeline import align_city

    cfg = AlignConfig(
        dataset=a["dataset"],
        city=a["city"],
        dataroot=Path(a["dataroot"]),
        osm=Path(a["pbf"]),
        out=Path(a["out"]),
        refine=True,
    )
    res = align_city(cfg)
    after = res.record.residual_after_m
    return {"kept_ways": res.stats.kept, "residual_after_median_m": getattr(after, "median", None)}


def stage_samples(a: dict[str, Any]) -> dict[str, Any]:
    """The nuScenes adapter's load_samples on the full tables (every sample_data row is read)."""
    from sdprep.datasets import get_adapter

    samples = get_adapter("nuscenes").load_samples(
        Path(a["dataroot"]), a["split"], "v1.0-trainval", Path(a["split_file"]), 1
    )
    return {"samples": len(samples)}


def stage_samples_devkit(a: dict[str, Any]) -> dict[str, Any]:
    """The same samples through the devkit's NuScenes (every table row held as a dict): the reference."""
    from sdprep.datasets.nuscenes import load_samples_devkit

    samples = load_samples_devkit(Path(a["dataroot"]), "v1.0-trainval", a["split"], Path(a["split_file"]))
    return {"samples": len(samples)}


def stage_rasterize(a: dict[str, Any]) -> dict[str, Any]:
    """``sdprep rasterize`` of one split into a new store."""
    from sdprep.raster import RasterConfig, rasterize

    cfg = RasterConfig(
        dataset="nuscenes",
        dataroot=Path(a["dataroot"]),
        version="v1.0-trainval",
        split=a["split"],
        split_file=Path(a["split_file"]),
        align_dir=None if a["align_dir"] is None else Path(a["align_dir"]),
        allow_missing_sd=a["align_dir"] is None,  # the real-schema world: GT only, SD tiles empty
        store=Path(a["store"]),
        workers=a["workers"],
        sd_vectors=a.get("sd_vectors", True),
    )
    s = rasterize(cfg)
    return {
        "samples": s.n_samples,
        "render_s": s.seconds,
        "kb_per_sample": s.bytes_per_sample / 1024,
        "polyline_kb_per_sample": s.polyline_bytes_per_sample / 1024,
    }


def stage_verify(a: dict[str, Any]) -> dict[str, Any]:
    """``sdprep verify`` of a store (default sample figures and metric samples)."""
    from sdprep.verify.run import verify_store

    rep = verify_store(Path(a["store"]), Path(a["out"]))
    return {"ok": bool(getattr(rep, "ok", True))}


def stage_epoch(a: dict[str, Any]) -> dict[str, Any]:
    """One epoch of StoreDataset through make_loader (2 workers, batch 32, no cameras)."""
    from sdprep.bev.dataset import StoreDataset
    from sdprep.bev.loader import make_loader

    ds = StoreDataset(Path(a["store"]))
    loader = make_loader(ds, batch_size=32, num_workers=2)
    loader.set_epoch(0)
    n = 0
    for batch in loader:
        n += int(batch["gt"].shape[0])
    del loader
    return {"samples": n}


class DevkitComparison:
    """The devkit's get_map_mask beside sdprep's tiles, pose by pose: its time, and lane / road IoU.

    A pose whose dividers the devkit fails on (its shapely 2 ``TypeError``) is counted and left out;
    ``worst`` is the lowest per-tile IoU of the tiles with > 500 devkit pixels in a channel.
    """

    LAYERS = ("lane", "road_segment", "lane_divider", "road_divider")

    def __init__(self) -> None:
        import numpy as np

        self.seconds, self.n, self.failures, self.worst = 0.0, 0, 0, 1.0
        self.inter, self.union = np.zeros(2), np.zeros(2)

    def add(self, nmap: Any, tile: Any, pose: Any, mask: Any) -> None:
        """Time the devkit on ``pose`` and compare its lane / road_segment with sdprep's ``mask``."""
        import numpy as np

        patch, angle = tile.devkit_patch(np.asarray(pose))
        t = time.perf_counter()
        try:
            dev = nmap.get_map_mask(patch, angle, list(self.LAYERS), canvas_size=tile.shape)
        except TypeError:
            self.failures += 1
            return
        finally:
            self.seconds += time.perf_counter() - t
        self.n += 1
        d, o = dev[:2].astype(bool), mask[:2].astype(bool)
        i, u = (o & d).reshape(2, -1).sum(1), (o | d).reshape(2, -1).sum(1)
        self.inter, self.union = self.inter + i, self.union + u
        for ii, uu, dd in zip(i, u, d.reshape(2, -1).sum(1), strict=True):
            if dd > 500:
                self.worst = min(self.worst, ii / uu)

    def result(self) -> dict[str, Any]:
        """Samples, failures, the devkit's ms per sample, IoU lane / road_segment, the worst tile."""
        total = self.n + self.failures
        iou = self.inter / self.union
        return {
            "samples": total,
            "devkit_failures": self.failures,
            "devkit_ms": self.seconds / total * 1e3,
            "iou_lane": float(iou[0]),
            "iou_road": float(iou[1]),
            "iou_worst_tile": float(self.worst),
        }


def stage_devkit(a: dict[str, Any]) -> dict[str, Any]:
    """GT only on the full-size maps: the devkit's get_map_mask and sdprep's renderer on the same poses.

    ``a["per_city"]`` samples of each city, spread over its scenes; per sample, four layers. IoU of
    lane and road_segment against the devkit over all of them, and the worst tile (with > 500 devkit
    pixels). Dividers the devkit fails on (its shapely 2 ``TypeError``) leave that sample out.
    """
    import numpy as np
    from nuscenes.map_expansion.map_api import NuScenesMap

    from sdprep.datasets import get_adapter
    from sdprep.frames import TileSpec
    from sdprep.raster.tiles import TileRasterizer

    adapter = get_adapter("nuscenes")
    dataroot = Path(a["dataroot"])
    samples = adapter.load_samples(dataroot, a["split"], "v1.0-trainval", Path(a["split_file"]), 1)
    tile = TileSpec()
    ours_s = 0.0
    cmp = DevkitComparison()
    for city in sorted({s.city for s in samples}):
        mine = [s for s in samples if s.city == city]
        sub = mine[:: max(1, len(mine) // a["per_city"])][: a["per_city"]]
        nmap = NuScenesMap(dataroot=str(dataroot), map_name=city)
        ours = TileRasterizer(tile, adapter.gt_layers(dataroot, city, 2.0).layers)
        poses = np.array([s.pose for s in sub])
        t = time.perf_counter()
        tiles = ours.render_many(poses)
        ours_s += time.perf_counter() - t
        for pose, mask in zip(poses, tiles, strict=True):
            cmp.add(nmap, tile, pose, mask)
    out = cmp.result()
    return {**out, "ours_gt_ms": ours_s / out["samples"] * 1e3}


#: A map in the nuScenes map-expansion schema that another project wrote from real streets
#: (../shared/data, beside a checkout of this repository; docs/scale.md).
REAL_SCHEMA_MAP = (
    Path(__file__).resolve().parents[2] / "shared/data/nuscenes-map-format/boston-thomaspark.json"
)


def real_schema_dataroot(root: Path) -> Path:
    """``root`` as a dataroot whose boston-seaport map is :data:`REAL_SCHEMA_MAP` (a link).

    The devkit opens only the four nuScenes map names, so the map takes one of them.
    """
    expansion = root / "maps" / "expansion"
    expansion.mkdir(parents=True, exist_ok=True)
    link = expansion / "boston-seaport.json"
    if not link.exists():
        link.symlink_to(REAL_SCHEMA_MAP)
    return root


def stage_devkit_real(a: dict[str, Any]) -> dict[str, Any]:
    """GT only on :data:`REAL_SCHEMA_MAP`: the devkit and sdprep on ``a["n"]`` poses on its lanes.

    The poses sit on lane vertices (seeded), any heading; sdprep renders them 64 at a time as a
    worker does. IoU of lane and road_segment against the devkit over all of them.
    """
    import math

    import numpy as np
    import shapely
    from nuscenes.map_expansion.map_api import NuScenesMap

    from sdprep.datasets import get_adapter
    from sdprep.frames import TileSpec
    from sdprep.raster.tiles import TileRasterizer

    root = real_schema_dataroot(Path(a["workdir"]) / "real_schema")
    city = get_adapter("nuscenes").gt_layers(root, "boston-seaport", 2.0)
    tile = TileSpec()
    ours = TileRasterizer(tile, city.layers)
    rng = np.random.default_rng(0)
    lanes = city.layers[0].tree.geometries
    poses = []
    for _ in range(a["n"]):
        xy = shapely.get_coordinates(lanes[rng.integers(len(lanes))])
        poses.append((*xy[rng.integers(len(xy))], rng.uniform(-math.pi, math.pi)))
    p = np.array(poses)
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        tiles = np.concatenate([ours.render_many(p[s0 : s0 + 64]) for s0 in range(0, len(p), 64)])
        best = min(best, time.perf_counter() - t)
    nmap = NuScenesMap(dataroot=str(root), map_name="boston-seaport")
    cmp = DevkitComparison()
    for pose, mask in zip(p, tiles, strict=True):
        cmp.add(nmap, tile, pose, mask)
    vertices = sum(len(r) for layer in city.layers for part in layer.parts for r in part)
    return {**cmp.result(), "ours_gt_ms": best / len(p) * 1e3, "vertices": int(vertices)}


def stage_real_world(a: dict[str, Any]) -> dict[str, Any]:
    """A v1.0-trainval dataroot on :data:`REAL_SCHEMA_MAP` (as boston-seaport): ``a["scenes"]`` drives.

    The drives follow its divider lines (the map has no lane centrelines), 41 keyframes each, no
    sweeps, no cameras; a split file of a quarter and all of the scenes. Returns the sample count.
    """
    import numpy as np
    import shapely
    from nuscenes.utils.splits import create_splits_scenes

    from sdprep.datasets import get_adapter
    from sdprep.synthetic.hdmap import LanePath
    from sdprep.synthetic.scale import SPLIT_FRACTIONS, _nuscenes_tables, _Tok
    from sdprep.synthetic.trajectories import plan_drives

    root = real_schema_dataroot(Path(a["workdir"]) / "real_world" / "nuscenes")
    layers = get_adapter("nuscenes").gt_layers(root, "boston-seaport", 2.0).layers
    paths = []
    for layer in layers[2:]:  # lane_divider, road_divider: both directions
        for k, line in enumerate(layer.tree.geometries):
            xy = shapely.get_coordinates(line)
            paths += [LanePath(f"{layer.name}-{k}", xy), LanePath(f"{layer.name}-{k}-back", xy[::-1])]
    rng = np.random.default_rng(0)
    drives = plan_drives(paths, a["scenes"], 41, rng)
    splits = create_splits_scenes(verbose=False)
    names = (list(splits["train"]) + list(splits["val"]))[: a["scenes"]]
    _nuscenes_tables(
        root / "v1.0-trainval",
        ["boston-seaport"],
        [("boston-seaport", d) for d in drives],
        names,
        0,
        [],
        _Tok(rng),
    )
    split_file = root / "splits.json"
    split_file.write_text(
        json.dumps({s: names[: max(1, round(f * len(names)))] for s, f in SPLIT_FRACTIONS.items()})
    )
    return {"samples": len(drives) * 41, "dataroot": str(root), "split_file": str(split_file)}


STAGES: dict[str, Callable[[dict[str, Any]], dict[str, Any]]] = {
    "generate": stage_generate,
    "import": stage_import,
    "align": stage_align,
    "samples": stage_samples,
    "samples_devkit": stage_samples_devkit,
    "rasterize": stage_rasterize,
    "verify": stage_verify,
    "epoch": stage_epoch,
    "devkit": stage_devkit,
    "devkit_real": stage_devkit_real,
    "real_world": stage_real_world,
}


def run_stage(name: str, **args: Any) -> dict[str, Any]:
    """Run stage ``name`` in a fresh interpreter; its last stdout line is its JSON result."""
    cmd = [sys.executable, __file__, "--stage", name, "--args", json.dumps(args, default=str)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"stage {name} failed:\n{proc.stderr[-3000:]}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    if not isinstance(result, dict):
        raise RuntimeError(f"stage {name}: its last stdout line is not a JSON object: {result!r}")
    return result


def _row(label: str, r: dict[str, Any], n: int | None = None) -> str:
    rate = f"{n / r['wall_s']:>10,.0f}" if n else f"{'':>10}"
    kids = ", ".join(f"{mb}" for mb in r["rss_children_mb"][:3]) or "-"
    return f"{label:<34}{r['wall_s']:>9.1f}{rate}{r['rss_self_mb']:>10.0f}   {kids}"


def main() -> None:
    """Generate the inputs (once per workdir), run every stage, print the tables."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", type=Path, default=None, help="keep inputs and stores here (reused)")
    p.add_argument("--scenes", type=int, default=850)
    p.add_argument("--keyframes-per-scene", type=int, default=41)
    p.add_argument("--sweeps", type=int, default=70, help="LIDAR_TOP sweeps per keyframe in the tables")
    p.add_argument("--padding-nodes", type=int, default=10_000_000)
    p.add_argument("--av2-logs", type=int, default=700)
    p.add_argument(
        "--parts",
        default="import,align,samples,rasterize,vectors,devkit,serial,real",
        help="comma-separated parts to run (a rerun in the same --workdir reuses inputs and alignments)",
    )
    p.add_argument("--stage", choices=sorted(STAGES), help=argparse.SUPPRESS)
    p.add_argument("--args", help=argparse.SUPPRESS)
    ns = p.parse_args()
    if ns.stage:
        print(json.dumps(_measure(lambda: STAGES[ns.stage](json.loads(ns.args)))))
        return
    if ns.workdir is None:
        with tempfile.TemporaryDirectory() as tmp:
            bench(Path(tmp), ns)
    else:
        ns.workdir.mkdir(parents=True, exist_ok=True)
        bench(ns.workdir, ns)


def bench(work: Path, ns: argparse.Namespace) -> None:
    """Every stage on the inputs in ``work`` (generated when absent)."""
    from sdprep.frames.cities import NUSCENES_CITIES

    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    inputs = work / "inputs"
    sizes_file = work / "inputs.json"
    if not sizes_file.exists():
        gen = run_stage(
            "generate",
            workdir=work,
            scenes=ns.scenes,
            keyframes_per_scene=ns.keyframes_per_scene,
            sweeps=ns.sweeps,
            padding_nodes=ns.padding_nodes,
            av2_logs=ns.av2_logs,
        )
        sizes_file.write_text(json.dumps(gen))
        print(f"generated in {gen['wall_s']:.0f} s")
    gen = json.loads(sizes_file.read_text())
    print(
        f"inputs: {gen['keyframes']:,} keyframes, {gen['sample_data_rows']:,} sample_data rows, "
        f"OSM PBF {gen['osm_nodes']:,} nodes ({gen['osm_mb']:.0f} MB), av2 {gen['av2_logs']} logs"
    )
    nus, pbf, split_file = (
        inputs / "nuscenes",
        inputs / "osm" / "scale.osm.pbf",
        inputs / "nuscenes" / "splits.json",
    )
    header = f"{'stage':<34}{'wall s':>9}{'items/s':>10}{'RSS MB':>10}   children RSS MB (largest first)"
    print(header)
    parts = set(ns.parts.split(","))
    if "import" in parts:
        r = run_stage("import", pbf=pbf)
        print(_row("OSM import (whole PBF)", r, gen["osm_nodes"]) + f"   ({r['kept']:,} road ways kept)")
    align_dir = work / "align"
    if "align" in parts:
        for city in NUSCENES_CITIES:
            r = run_stage("align", dataset="nuscenes", city=city.name, dataroot=nus, pbf=pbf, out=align_dir)
            print(_row(f"align {city.name}", r))
        if gen["av2_logs"]:
            av2 = inputs / "av2"
            r = run_stage("align", dataset="av2", city="PIT", dataroot=av2, pbf=pbf, out=work / "align_av2")
            print(_row(f"align av2 PIT ({gen['av2_logs']} logs)", r))
    if "samples" in parts:
        r = run_stage("samples", dataroot=nus, split="all", split_file=split_file)
        print(_row(f"load samples ({gen['sample_data_rows']:,} sd rows)", r, r["samples"]))
        r = run_stage("samples_devkit", dataroot=nus, split="all", split_file=split_file)
        print(_row("  the same through devkit NuScenes", r, r["samples"]))
    for size in SIZES if "rasterize" in parts else ():
        store = work / f"{size}.zarr"
        r = rasterize_stage(nus, size, split_file, align_dir, store, workers=2)
        print(
            _row(f"rasterize --workers 2, {size}", r, r["samples"])
            + f"   render {r['render_s']:.1f} s = {r['samples'] / r['render_s']:,.0f}/s, "
            + f"{r['kb_per_sample']:.1f} KB/sample"
        )
        v = run_stage("verify", store=store, out=work / f"verify_{size}")
        print(_row(f"verify, {size}", v))
        e = run_stage("epoch", store=store)
        print(_row(f"Dataset epoch (2 workers), {size}", e, e["samples"]))
    devkit_ms = None
    real_devkit: dict[str, Any] | None = None  # the devkit_real stage, run once for both parts
    if "devkit" in parts:
        d = run_stage("devkit", dataroot=nus, split="all", split_file=split_file, per_city=50)
        devkit_ms = d["devkit_ms"]
        print(
            f"GT only on the full-size maps ({d['samples']} samples, {d['devkit_failures']} raised "
            f"TypeError in the devkit): devkit get_map_mask {d['devkit_ms']:.1f} ms, sdprep "
            f"{d['ours_gt_ms']:.2f} ms per sample; IoU lane {d['iou_lane']:.4f}, road "
            f"{d['iou_road']:.4f}, worst tile {d['iou_worst_tile']:.4f}"
        )
        if REAL_SCHEMA_MAP.is_file():
            r = real_devkit = run_stage("devkit_real", workdir=work, n=200)
            print(
                f"GT only on the real-schema map ({r['samples']} samples, {r['vertices']:,} map vertices): "
                f"devkit {r['devkit_ms']:.1f} ms, sdprep {r['ours_gt_ms']:.2f} ms per sample "
                f"({r['devkit_ms'] / r['ours_gt_ms']:.0f}x); IoU lane {r['iou_lane']:.4f}, road "
                f"{r['iou_road']:.4f}"
            )
        else:
            print(f"GT on the real-schema map: left out ({REAL_SCHEMA_MAP} is not present)")
    if "vectors" in parts:
        vectors_cost(work, nus, split_file, align_dir)
    if "serial" in parts:
        per_sample_cost(work, nus, split_file, align_dir, devkit_ms)
    if "real" in parts and REAL_SCHEMA_MAP.is_file():
        w = run_stage("real_world", workdir=work, scenes=ns.scenes)
        d = real_devkit or run_stage("devkit_real", workdir=work, n=200)
        print(
            f"the real-schema map as boston-seaport: {w['samples']:,} keyframes on its divider lines, "
            f"no SD; the devkit's GT there {d['devkit_ms']:.1f} ms per sample"
        )
        real = Path(w["dataroot"])
        per_sample_cost(work, real, Path(w["split_file"]), None, d["devkit_ms"], label=", real-schema map")
    elif "real" in parts:
        print(f"part real: left out ({REAL_SCHEMA_MAP} is not present)")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


def per_sample_cost(
    work: Path,
    nus: Path,
    split_file: Path,
    align_dir: Path | None,
    devkit_ms: float | None = None,
    repeats: int = 2,
    label: str = "",
) -> None:
    """(t_all - t_quarter) / (n_all - n_quarter) of serial rasterize runs: start-up cancels.

    Each size runs ``repeats`` times and keeps its fastest run: a run's start-up (reading the full
    tables, the HD maps, the STRtrees; about a minute) varies by seconds between runs, which over
    the 26,000 samples between a quarter and all is ~0.2 ms per sample. With ``devkit_ms`` (the
    ``devkit`` part, run first) the whole-run cost is also given as a ratio to the devkit's GT-only
    cost on the same maps. Without ``align_dir`` the runs have no SD (``allow_missing_sd``).
    """
    serial: dict[str, dict[str, Any]] = {}
    for size in ("quarter", "all"):
        for _ in range(repeats):
            r = rasterize_stage(nus, size, split_file, align_dir, work / f"serial_{size}.zarr", workers=1)
            print(_row(f"rasterize --workers 1, {size}", r, r["samples"]))
            if size not in serial or r["wall_s"] < serial[size]["wall_s"]:
                serial[size] = r
        _rm(work / f"serial_{size}.zarr")
    q, h = serial["quarter"], serial["all"]
    dn = h["samples"] - q["samples"]
    whole_ms = (h["wall_s"] - q["wall_s"]) / dn * 1e3
    ratio = f", {devkit_ms / whole_ms:.0f}x the devkit's GT alone" if devkit_ms else ""
    print(
        f"per-sample cost on one core{label} (difference all - quarter, best of {repeats}, {dn:,} samples): "
        f"{whole_ms:.2f} ms whole run{ratio}, "
        f"{(h['render_s'] - q['render_s']) / dn * 1e3:.2f} ms render phase"
    )


def rasterize_stage(
    nus: Path,
    split: str,
    split_file: Path,
    align_dir: Path | None,
    store: Path,
    workers: int,
    sd_vectors: bool = True,
) -> dict[str, Any]:
    """The ``rasterize`` stage of ``split`` into a new ``store`` (removed first when present)."""
    _rm(store)
    return run_stage(
        "rasterize",
        dataroot=nus,
        split=split,
        split_file=split_file,
        align_dir=align_dir,
        store=store,
        workers=workers,
        sd_vectors=sd_vectors,
    )


def vectors_cost(work: Path, nus: Path, split_file: Path, align_dir: Path, repeats: int = 2) -> None:
    """Part ``vectors``: rasterize all samples (--workers 2) with and without the SD polylines, alternated.

    Each configuration runs ``repeats`` times (with, without, with, without ...) and keeps its fastest
    run; the ratio of the wall times, of the render phases and of the store bytes is the polylines' cost.
    """
    best: dict[bool, dict[str, Any]] = {}
    for _ in range(repeats):
        for vectors in (True, False):
            store = work / f"vectors_{int(vectors)}.zarr"
            r = rasterize_stage(nus, "all", split_file, align_dir, store, workers=2, sd_vectors=vectors)
            label = "with" if vectors else "without"
            print(
                _row(f"rasterize --workers 2, all, {label} polylines", r, r["samples"])
                + f"   render {r['render_s']:.1f} s, tiles {r['kb_per_sample']:.2f} KB/sample, "
                + f"polylines {r['polyline_kb_per_sample']:.2f} KB/sample"
            )
            if vectors not in best or r["wall_s"] < best[vectors]["wall_s"]:
                best[vectors] = r
            _rm(store)
    on, off = best[True], best[False]
    total_on = on["kb_per_sample"] + on["polyline_kb_per_sample"]
    print(
        f"SD polylines (best of {repeats}): whole run {on['wall_s']:.1f} s vs {off['wall_s']:.1f} s "
        f"(+{100 * (on['wall_s'] / off['wall_s'] - 1):.1f} %), render {on['render_s']:.1f} s vs "
        f"{off['render_s']:.1f} s (+{100 * (on['render_s'] / off['render_s'] - 1):.1f} %); store "
        f"{total_on:.2f} vs {off['kb_per_sample']:.2f} KB/sample "
        f"(+{100 * (total_on / off['kb_per_sample'] - 1):.1f} %, "
        f"polylines {100 * on['polyline_kb_per_sample'] / total_on:.1f} % of the store)"
    )


def _rm(path: Path) -> None:
    import shutil

    if path.exists():
        shutil.rmtree(path)


if __name__ == "__main__":
    main()
