"""Sdprep's hand-written infrastructure against the libraries that do the same job (bench/RESULTS.md).

Parts (``--parts``, comma-separated):

- ``tables``: the keyframe rows of a v1.0-trainval ``sample_data.json`` (2.6 M rows at full size)
  and the LIDAR_TOP keyframes' rows of ``ego_pose.json``, read by sdprep's streaming reader
  (:func:`sdprep.datasets.nuscenes.iter_table_rows`: a regex skips sweeps undecoded, ``json.loads``
  decodes the rest), by msgspec (typed decoding of only the fields needed, the whole file at once:
  msgspec has no streaming decoder), by sdprep's splitter with msgspec decoding each kept row, and
  by ijson (yajl2_c, streaming). Each reader runs in its own interpreter: wall time and that
  process's peak RSS (``ru_maxrss``); all four must give the same rows. ``--tables DIR`` is the
  table folder (``bench/bench_scale.py`` generates the full-size one under
  ``WORKDIR/inputs/nuscenes/v1.0-trainval``); without it a table set of ``--rows`` sample_data rows
  is generated here.
- ``lock``: taking and releasing the local writer lock (:func:`sdprep.store.zarr_store.writer_lock`)
  against ``filelock.FileLock``, and what each does with a lock left by a dead process.
- ``shards``: whole-shard writes and reads of a default ``gt`` array (shards of 64 samples, chunks
  of 8, zstd 3) through sdprep's direct encoder / decoder, zarr's own path, zarr with the ``zarrs``
  codec pipeline, and tensorstore; shards/s, best of ``--repeats``, all in this process, every path
  checked to give the same arrays.
- ``records``: lines of code of :mod:`sdprep.records` against the same records as msgspec Structs
  (counted, not timed; the argument is in bench/RESULTS.md).

    python bench/bench_libraries.py --parts tables --tables W/inputs/nuscenes/v1.0-trainval
    python bench/bench_libraries.py --parts lock,shards
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

# msgspec and tensorstore are typed and ijson has no stubs; each comes with the bench extra and is
# imported where it is measured, its ignore covering the checkout without the extra (unused-ignore:
# with the extra installed a code there matches nothing).

CHANNELS = (
    "LIDAR_TOP",
    "CAM_FRONT_LEFT",
    "CAM_FRONT",
    "CAM_FRONT_RIGHT",
    "CAM_BACK_LEFT",
    "CAM_BACK",
    "CAM_BACK_RIGHT",
)

# ---------------------------------------------------------------- tables


def _channel_of_calib(root: Path) -> dict[str, str]:
    sensors = {r["token"]: r["channel"] for r in json.loads((root / "sensor.json").read_text())}
    return {
        r["token"]: sensors[r["sensor_token"]]
        for r in json.loads((root / "calibrated_sensor.json").read_text())
    }


Rows = tuple[dict[str, dict[str, tuple[str, str, str]]], dict[str, tuple[list[float], list[float]]]]


def _file(kf: dict[str, dict[str, tuple[str, str, str]]], ch: str, row: tuple[str, str, str, str]) -> None:
    sample_token, filename, ego, calib = row
    kf.setdefault(sample_token, {})[ch] = (filename, ego, calib)


def _lidar_poses(kf: dict[str, dict[str, tuple[str, str, str]]]) -> set[str]:
    return {d["LIDAR_TOP"][1] for d in kf.values() if "LIDAR_TOP" in d}


def read_ours(root: Path) -> Rows:
    """Sdprep's reader, as :func:`sdprep.datasets.nuscenes.read_keyframes` uses it."""
    from sdprep.datasets.nuscenes import _NOT_KEY_FRAME, _TOKEN, iter_table_rows

    chan = _channel_of_calib(root)
    kf: dict[str, dict[str, tuple[str, str, str]]] = {}
    for r in iter_table_rows(root / "sample_data.json", lambda t: _NOT_KEY_FRAME.search(t) is None):
        ch = chan[r["calibrated_sensor_token"]]
        if r["is_key_frame"] and ch in CHANNELS:
            _file(
                kf, ch, (r["sample_token"], r["filename"], r["ego_pose_token"], r["calibrated_sensor_token"])
            )
    want = _lidar_poses(kf)

    def keep(text: str) -> bool:
        m = _TOKEN.search(text)
        return m is not None and m.group(1) in want

    poses = {
        r["token"]: (r["translation"], r["rotation"]) for r in iter_table_rows(root / "ego_pose.json", keep)
    }
    return kf, poses


def read_msgspec(root: Path) -> Rows:
    """msgspec: the whole file decoded into Structs of only the fields needed."""
    import msgspec  # type: ignore[import-not-found, unused-ignore]
    from _msgspec_rows import EgoPoseRow, SampleDataRow

    chan = _channel_of_calib(root)
    kf: dict[str, dict[str, tuple[str, str, str]]] = {}
    rows = msgspec.json.decode((root / "sample_data.json").read_bytes(), type=list[SampleDataRow])
    for r in rows:
        ch = chan[r.calibrated_sensor_token]
        if r.is_key_frame and ch in CHANNELS:
            _file(kf, ch, (r.sample_token, r.filename, r.ego_pose_token, r.calibrated_sensor_token))
    del rows
    want = _lidar_poses(kf)
    poses = {
        p.token: (p.translation, p.rotation)
        for p in msgspec.json.decode((root / "ego_pose.json").read_bytes(), type=list[EgoPoseRow])
        if p.token in want
    }
    return kf, poses


def read_ours_msgspec(root: Path) -> Rows:
    """Sdprep's splitter and filters, msgspec decoding each kept row (typed) instead of json.loads."""
    import msgspec  # type: ignore[import-not-found, unused-ignore]
    from _msgspec_rows import EgoPoseRow, SampleDataRow

    from sdprep.datasets import nuscenes

    sd_dec, pose_dec = msgspec.json.Decoder(SampleDataRow), msgspec.json.Decoder(EgoPoseRow)
    chan = _channel_of_calib(root)
    kf: dict[str, dict[str, tuple[str, str, str]]] = {}
    kept: list[str] = []

    def keep_sd(text: str) -> bool:
        if nuscenes._NOT_KEY_FRAME.search(text) is None:
            kept.append(text)
        return False

    for _ in nuscenes.iter_table_rows(root / "sample_data.json", keep_sd):
        pass
    for text in kept:
        r = sd_dec.decode(text)
        ch = chan[r.calibrated_sensor_token]
        if r.is_key_frame and ch in CHANNELS:
            _file(kf, ch, (r.sample_token, r.filename, r.ego_pose_token, r.calibrated_sensor_token))
    kept.clear()
    want = _lidar_poses(kf)

    def keep_pose(text: str) -> bool:
        m = nuscenes._TOKEN.search(text)
        if m is not None and m.group(1) in want:
            kept.append(text)
        return False

    for _ in nuscenes.iter_table_rows(root / "ego_pose.json", keep_pose):
        pass
    poses = {p.token: (p.translation, p.rotation) for p in map(pose_dec.decode, kept)}
    return kf, poses


def read_ijson(root: Path) -> Rows:
    """Ijson (the yajl2_c backend), streaming: every row decoded into a dict."""
    import ijson  # type: ignore[import-untyped, import-not-found, unused-ignore]

    backend = ijson.get_backend("yajl2_c")
    chan = _channel_of_calib(root)
    kf: dict[str, dict[str, tuple[str, str, str]]] = {}
    with open(root / "sample_data.json", "rb") as fh:
        for r in backend.items(fh, "item"):
            ch = chan[r["calibrated_sensor_token"]]
            if r["is_key_frame"] and ch in CHANNELS:
                _file(
                    kf,
                    ch,
                    (r["sample_token"], r["filename"], r["ego_pose_token"], r["calibrated_sensor_token"]),
                )
    want = _lidar_poses(kf)
    poses = {}
    with open(root / "ego_pose.json", "rb") as fh:
        for p in backend.items(fh, "item", use_float=True):
            if p["token"] in want:
                poses[p["token"]] = (p["translation"], p["rotation"])
    return kf, poses


READERS: dict[str, Callable[[Path], Rows]] = {
    "sdprep (regex + json.loads)": read_ours,
    "msgspec (typed, whole file)": read_msgspec,
    "sdprep splitter + msgspec rows": read_ours_msgspec,
    "ijson (yajl2_c)": read_ijson,
}


def _digest(rows: Rows) -> str:
    import hashlib

    kf, poses = rows
    text = json.dumps([sorted((k, sorted(v.items())) for k, v in kf.items()), sorted(poses.items())])
    return hashlib.sha256(text.encode()).hexdigest()


def reader_child(name: str, root: Path) -> None:
    """One reader in this (fresh) interpreter: prints wall s, peak RSS MB, rows and a digest.

    The modules are imported before the clock starts (sdprep's table reader sits in the nuScenes
    adapter, which imports shapely and the devkit's helpers); the peak RSS includes them for all.
    """
    import ijson  # noqa: F401  # type: ignore[import-untyped, import-not-found, unused-ignore]
    import msgspec  # noqa: F401  # type: ignore[import-not-found, unused-ignore]

    import sdprep.datasets.nuscenes  # noqa: F401

    t = time.perf_counter()
    rows = READERS[name](root)
    wall = time.perf_counter() - t
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(
        json.dumps(
            {
                "wall_s": wall,
                "rss_mb": peak_mb,
                "samples": len(rows[0]),
                "poses": len(rows[1]),
                "digest": _digest(rows),
            }
        )
    )


def bench_tables(root: Path, repeats: int) -> None:
    """Each reader in its own interpreter, interleaved, best of ``repeats``; prints the table."""
    n_sd = 0
    with open(root / "sample_data.json", "rb") as fh:  # rows: each has one "sample_token" key
        while chunk := fh.read(1 << 24):
            n_sd += chunk.count(b'"sample_token"')
    mb = (root / "sample_data.json").stat().st_size / 1e6
    print(
        f"tables {root}: sample_data ~{n_sd:,} rows ({mb:.0f} MB), "
        f"ego_pose {(root / 'ego_pose.json').stat().st_size / 1e6:.0f} MB"
    )
    print(f"| reader | wall s (best of {repeats}) | peak RSS MB | vs sdprep: time / RSS | same rows |")
    print("| --- | --- | --- | --- | --- |")
    base: dict[str, Any] | None = None
    results: dict[str, dict[str, Any]] = {}
    for _ in range(repeats):  # interleaved, so that a change of load hits every reader alike
        for name in READERS:
            out = subprocess.run(
                [sys.executable, __file__, "--reader-child", name, "--tables", str(root)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout
            r = json.loads(out.strip().splitlines()[-1])
            best = results.get(name)
            if best is None or r["wall_s"] < best["wall_s"]:
                r["rss_mb"] = max(r["rss_mb"], best["rss_mb"]) if best else r["rss_mb"]
                results[name] = r
    for name, r in results.items():
        base = base or r
        same = "yes" if r["digest"] == base["digest"] else "NO"
        print(
            f"| {name} | {r['wall_s']:.2f} | {r['rss_mb']:.0f} | {r['wall_s'] / base['wall_s']:.2f}x / "
            f"{r['rss_mb'] / base['rss_mb']:.2f}x | {same} ({r['samples']:,} samples, {r['poses']:,} poses) |"
        )


def generate_tables(out: Path, rows: int) -> Path:
    """A v1.0-trainval table set of about ``rows`` sample_data rows (sdprep.synthetic.scale)."""
    from sdprep.synthetic.scale import ScaleConfig, write_nuscenes_scale

    scenes = min(850, max(4, rows // (41 * (70 + 6))))
    cfg = ScaleConfig(n_scenes=scenes, sweeps_per_keyframe=70, osm_padding_nodes=0, av2_logs=0)
    write_nuscenes_scale(cfg, out, np.random.default_rng(cfg.seed))
    return out / "v1.0-trainval"


# ---------------------------------------------------------------- lock


def bench_lock(repeats: int) -> None:
    """Acquire + release of each lock, and what each does with a dead holder's lock."""
    import filelock

    from sdprep.store.location import StoreLocation
    from sdprep.store.zarr_store import writer_lock

    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "s.zarr"
        store.mkdir()
        n = 2000

        def ours() -> None:
            for _ in range(n):
                with writer_lock(StoreLocation.parse(store)):
                    pass

        def theirs() -> None:
            lock = filelock.FileLock(str(store / "fl.lock"))
            for _ in range(n):
                with lock:
                    pass

        t_ours = min(_timed(ours) for _ in range(repeats)) / n * 1e6
        t_fl = min(_timed(theirs) for _ in range(repeats)) / n * 1e6
        # a lock left by a process that is gone: ours names the holder and takes it over
        (store / ".sdprep-writer.lock").write_text(f"{os.uname().nodename} 999999999\n")
        with writer_lock(StoreLocation.parse(store)) as note:
            ours_stale = note
    print("| lock | us per acquire + release | a second writer | a lock of a dead process |")
    print("| --- | --- | --- | --- |")
    print(
        f"| sdprep writer_lock (O_EXCL file + host/pid) | {t_ours:.0f} | refused, one line naming "
        f"host and pid | taken over, said so ({ours_stale!r}) |"
    )
    print(
        f"| filelock.FileLock (fcntl.flock) | {t_fl:.0f} | waits (or Timeout); holder unknown | "
        "the kernel drops a flock with its process: nothing left |"
    )


def _timed(fn: Callable[[], None]) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


# ---------------------------------------------------------------- shards


def bench_shards(repeats: int, n_shards: int) -> None:
    """Whole-shard writes and reads through each path, interleaved, best of ``repeats``."""
    import zarr

    from sdprep.frames.tile import TileSpec
    from sdprep.store.shard_codec import ShardReader, shard_encoder
    from sdprep.store.zarr_store import tile_compressors

    tile = TileSpec()
    shape = (4, *tile.shape)
    shard, chunk = 64, 8
    n = shard * n_shards
    rng = np.random.default_rng(0)
    # tiles like GT masks: blobs and lines of 0/1 (random bits would not compress as tiles do)
    base = np.zeros((shard, *shape), np.uint8)
    for s in range(shard):
        for ch in range(4):
            row0, col0 = rng.integers(0, shape[1] - 40), rng.integers(0, shape[2] - 200)
            base[s, ch, row0 : row0 + 40, col0 : col0 + 200] = 1
            base[s, ch, :, (s * 7 + ch * 13) % shape[2]] = 1
    blocks = [np.roll(base, k, axis=3) for k in range(n_shards)]
    raw_mb = base.nbytes * n_shards / 1e6

    def create(path: Path) -> Any:
        root = zarr.open_group(str(path), mode="w", zarr_format=3)
        return root.create_array(
            "gt",
            shape=(n, *shape),
            dtype="uint8",
            chunks=(chunk, *shape),
            shards=(shard, *shape),
            compressors=tile_compressors(),
            fill_value=0,
        )

    rows: list[tuple[str, float, float, float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        ref_path = Path(tmp) / "ref.zarr"

        def write_direct(path: Path) -> None:
            arr = create(path)
            enc = shard_encoder(arr)
            assert enc is not None
            for k, b in enumerate(blocks):
                enc.write(k * shard, b)

        def write_zarr(path: Path) -> None:
            arr = create(path)
            for k, b in enumerate(blocks):
                arr[k * shard : (k + 1) * shard] = b

        def read_direct(path: Path) -> list[np.ndarray]:
            arr = zarr.open_array(str(path / "gt"), mode="r")
            reader = ShardReader(arr)
            return [reader.read(k) for k in range(n_shards)]

        def read_zarr(path: Path) -> list[np.ndarray]:
            arr = zarr.open_array(str(path / "gt"), mode="r")
            return [np.asarray(arr[k * shard : (k + 1) * shard]) for k in range(n_shards)]

        def with_zarrs(fn: Callable[[Path], Any]) -> Callable[[Path], Any]:
            def run(path: Path) -> Any:
                with zarr.config.set({"codec_pipeline.path": "zarrs.ZarrsCodecPipeline"}):
                    return fn(path)

            return run

        def ts_spec(path: Path) -> dict[str, Any]:
            return {"driver": "zarr3", "kvstore": {"driver": "file", "path": str(path / "gt")}}

        def write_ts(path: Path) -> None:
            import tensorstore as ts  # type: ignore[import-not-found, unused-ignore]

            create(path)  # the same metadata, written by zarr
            t = ts.open(ts_spec(path), open=True).result()
            for k, b in enumerate(blocks):
                t[k * shard : (k + 1) * shard].write(b).result()

        def read_ts(path: Path) -> list[np.ndarray]:
            import tensorstore as ts  # type: ignore[import-not-found, unused-ignore]

            t = ts.open(ts_spec(path), open=True).result()
            return [t[k * shard : (k + 1) * shard].read().result() for k in range(n_shards)]

        write_direct(ref_path)
        ref = read_zarr(ref_path)
        paths = {
            "sdprep direct (ShardEncoder / ShardReader)": (write_direct, read_direct),
            "zarr (default codec pipeline)": (write_zarr, read_zarr),
            "zarr + zarrs codec pipeline": (with_zarrs(write_zarr), with_zarrs(read_zarr)),
            "tensorstore": (write_ts, read_ts),
        }
        # best wall s of write and read, and the CPU s (every thread of this process) of those runs
        best: dict[str, list[float]] = {name: [np.inf, np.inf, np.inf, np.inf] for name in paths}
        for rep in range(repeats):  # interleaved
            for i, (name, (write, read)) in enumerate(paths.items()):
                path = Path(tmp) / f"{i}_{rep}.zarr"
                t, c = time.perf_counter(), time.process_time()
                write(path)
                wall, cpu = time.perf_counter() - t, time.process_time() - c
                if wall < best[name][0]:
                    best[name][0], best[name][2] = wall, cpu
                t, c = time.perf_counter(), time.process_time()
                got = read(path)
                wall, cpu = time.perf_counter() - t, time.process_time() - c
                if wall < best[name][1]:
                    best[name][1], best[name][3] = wall, cpu
                same_bytes = _same_files(ref_path / "gt", path / "gt")
                if not all(np.array_equal(a, b) for a, b in zip(got, ref, strict=True)):
                    raise SystemExit(f"{name}: read back arrays differ from the reference")
                if rep == 0:
                    print(f"{name}: shard files byte-identical to sdprep's: {same_bytes}")
        for name, (w, r, wc, rc) in best.items():
            rows.append((name, n_shards / w, n_shards / r, wc / w, rc / r))
    print(
        f"\n{n_shards} shards of {shard} default gt tiles (4 x {shape[1]} x {shape[2]}), "
        f"{raw_mb:.0f} MB raw; best of {repeats}"
    )
    # per CPU second: what a path costs when the cores are shared (a loaded machine gives each
    # thread a slice; a path with more threads gets more slices, not more speed)
    print(
        "| path | write shards/s | read shards/s | write / read vs sdprep | cores busy write / read "
        "| write / read shards per CPU s | per CPU s vs sdprep |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    w0, r0 = rows[0][1], rows[0][2]
    wc0, rc0 = rows[0][1] / rows[0][3], rows[0][2] / rows[0][4]
    for name, w, r, wc, rc in rows:
        print(
            f"| {name} | {w:.1f} | {r:.1f} | {w / w0:.2f}x / {r / r0:.2f}x | {wc:.2f} / {rc:.2f} "
            f"| {w / wc:.0f} / {r / rc:.0f} | {w / wc / wc0:.2f}x / {r / rc / rc0:.2f}x |"
        )


def _same_files(a: Path, b: Path) -> bool:
    fa = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name != "zarr.json")
    fb = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name != "zarr.json")
    return fa == fb and all((a / f).read_bytes() == (b / f).read_bytes() for f in fa)


# ---------------------------------------------------------------- records


def bench_records(alignment: Path | None, store: Path | None) -> None:
    """Lines of sdprep.records, and how far its JSON is from what a generic converter writes.

    cattrs and msgspec (un)structure a record field by field, in field order, under the field's
    name. For each record read from a real file (``--alignment`` an align record, ``--store`` a
    store), this counts the JSON keys that are not a field of that name (renamed or flattened:
    each needs a hand-written hook) and whether the document's key order is the field order
    (otherwise the files change, or the fields, and so the constructor's positional order, must).
    """
    import ast
    import dataclasses

    import sdprep.records as records

    src = Path(records.__file__).read_text()
    tree = ast.parse(src)
    conv = sum(
        (n.end_lineno or n.lineno) - n.lineno + 1
        for n in ast.walk(tree)
        if isinstance(n, ast.FunctionDef) and n.name in ("to_dict", "from_dict")
    )
    classes = [n.name for n in tree.body if isinstance(n, ast.ClassDef)]
    print(
        f"sdprep/records.py: {len(src.splitlines())} lines, {len(classes)} record classes, "
        f"to_dict / from_dict: {conv} lines"
    )
    docs: list[tuple[str, Any]] = []
    if alignment is not None:
        docs.append(("AlignmentRecord", records.AlignmentRecord.from_dict(json.loads(alignment.read_text()))))
    if store is not None:
        from sdprep.store import open_store

        docs.append(("StoreManifest", open_store(store).manifest))
    print("| record | fields | JSON keys | keys not a field of that name | JSON order = field order |")
    print("| --- | --- | --- | --- | --- |")
    for name, rec in docs:
        fields = [f.name for f in dataclasses.fields(rec)]
        keys = list(rec.to_dict())
        odd = [k for k in keys if k not in fields]
        common = [k for k in keys if k in fields]
        in_order = common == [f for f in fields if f in common]
        print(f"| {name} | {len(fields)} | {len(keys)} | {len(odd)} ({', '.join(odd)}) | {in_order} |")


def main() -> None:
    """Run the parts asked for."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default="tables,lock,shards,records")
    p.add_argument("--tables", type=Path, help="a v1.0-trainval table folder (default: generate one)")
    p.add_argument("--rows", type=int, default=300_000, help="sample_data rows of a generated table set")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--shards", type=int, default=16)
    p.add_argument("--alignment", type=Path, help="records: an alignment record (OUT/alignment/<city>.json)")
    p.add_argument("--store", type=Path, help="records: a store, for its manifest")
    p.add_argument("--reader-child", help=argparse.SUPPRESS)
    ns = p.parse_args()
    if ns.reader_child:
        reader_child(ns.reader_child, ns.tables)
        return
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    parts = set(ns.parts.split(","))
    if "tables" in parts:
        if ns.tables is None:
            with tempfile.TemporaryDirectory() as tmp:
                bench_tables(generate_tables(Path(tmp), ns.rows), ns.repeats)
        else:
            bench_tables(ns.tables, ns.repeats)
    if "lock" in parts:
        bench_lock(ns.repeats)
    if "shards" in parts:
        bench_shards(ns.repeats, ns.shards)
    if "records" in parts:
        bench_records(ns.alignment, ns.store)
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
