"""Digest of every output the pipeline writes for the demo world: to show a refactor changed no byte.

Builds the demo's nuScenes world (and a small av2 world), runs align --refine and rasterize on them
with the library's defaults, and prints one JSON object: a sha256 per store array (its decoded values)
and per alignment record / manifest (canonical JSON without the fields that hold a time, a version
string or an absolute path). Run it before and after a change and compare:

    python bench/output_digest.py --workdir /tmp/a > before.json
    (change the code)
    python bench/output_digest.py --workdir /tmp/b > after.json
    python bench/output_digest.py --compare before.json after.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

STRICT = "--strict" in sys.argv

# Fields that depend on when / where / with which sdprep version a file was written, not on its content.
# The config hash covers the absolute paths of the sources: compare it only between runs of the same
# --workdir (see --strict).
VOLATILE = {"created", "sdprep_version", "sources", "file", "hd_map", "dataroot", "align_dir"}


def _canonical(doc: Any) -> Any:
    if isinstance(doc, dict):
        skip = VOLATILE if STRICT else VOLATILE | {"config_hash"}
        return {k: _canonical(v) for k, v in sorted(doc.items()) if k not in skip}
    if isinstance(doc, list):
        return [_canonical(v) for v in doc]
    return doc


def _digest_json(doc: Any) -> str:
    return hashlib.sha256(json.dumps(_canonical(doc), sort_keys=True).encode()).hexdigest()


def digest_store(path: Path) -> dict[str, str]:
    """sha256 of each array's values (dtype, shape, bytes) and of the manifest."""
    import zarr

    from sdprep.store.zarr_store import MANIFEST_ATTR

    root: Any = zarr.open_group(str(path), mode="r", zarr_format=3)
    out = {"manifest": _digest_json(dict(root.attrs[MANIFEST_ATTR]))}  # as stored, not re-parsed
    for name in sorted(root.array_keys()):
        arr = np.asarray(root[name][...])
        h = hashlib.sha256(f"{arr.dtype.str}{arr.shape}".encode())
        h.update(
            "\x00".join(map(str, arr.ravel().tolist())).encode()
            if arr.dtype.kind in "OUT" or arr.dtype.char == "T"
            else arr.tobytes()
        )
        out[name] = h.hexdigest()
    return out


def run(workdir: Path) -> dict[str, Any]:
    """Build, align, rasterize; the digests."""
    import shutil

    from sdprep.align import AlignConfig, align_city
    from sdprep.raster.job import RasterConfig, rasterize
    from sdprep.synthetic import Misalignment, WorldConfig, build_world

    shutil.rmtree(workdir, ignore_errors=True)
    out: dict[str, Any] = {}
    nus = build_world(
        WorldConfig(city="boston", seed=0, n_scenes=4, misalignment=Misalignment(4.0, -3.0, 0.3, 1.0)),
        workdir / "nus",
        overwrite=True,
    )
    av2 = build_world(
        WorldConfig(dataset="av2", city="PIT", seed=7, n_scenes=3), workdir / "av2", overwrite=True
    )
    for tag, world, dataset, split in (
        ("nuscenes", nus, "nuscenes", "mini_train"),
        ("av2", av2, "av2", "train"),
    ):
        align = workdir / f"{tag}_align"
        res = align_city(
            AlignConfig(
                dataset=dataset,
                city=world.city,
                dataroot=world.dataroot,
                osm=world.osm_paths[-1],
                out=align,
                refine=True,
            )
        )
        out[f"{tag}/alignment"] = _digest_json(json.loads(res.record_path.read_text()))
        out[f"{tag}/skeleton"] = hashlib.sha256(res.skeleton_path.read_bytes()).hexdigest()
        for workers in (1, 2):
            store = workdir / f"{tag}_{workers}.zarr"
            rasterize(
                RasterConfig(
                    dataset=dataset,  # type: ignore[arg-type]
                    dataroot=world.dataroot,
                    align_dir=align,
                    store=store,
                    split=split,
                    version=world.truth["version"],
                    shard_size=16,
                    sd_margin_px=8,
                    workers=workers,
                )
            )
            for k, v in digest_store(store).items():
                out[f"{tag}/store_w{workers}/{k}"] = v
    return out


def main() -> None:
    """CLI: digest or compare."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", type=Path)
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    ap.add_argument(
        "--strict", action="store_true", help="also compare config hashes (both runs in the same --workdir)"
    )
    args = ap.parse_args()
    if args.compare:
        a, b = (json.loads(p.read_text()) for p in args.compare)
        diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        for k in diff:
            print(f"DIFFERENT {k}: {a.get(k)} vs {b.get(k)}")
        print(f"{len(a.keys() | b.keys()) - len(diff)} equal, {len(diff)} different")
        sys.exit(1 if diff else 0)
    if args.workdir is None:
        ap.error("--workdir or --compare is required")
    print(json.dumps(run(args.workdir), indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
