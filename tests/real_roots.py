"""Dataroots of the real data in ../shared/data, laid out as users lay them out, with OSM aligned.

The tests, ``bench/bench_verify_shift.py`` and ``bench/bench_corrupt.py`` build their real stores from
these (:func:`nuscenes_store`, :func:`av2_store`); the callers hold
../shared/data (the ``shared_data`` fixture of tests/conftest.py skips where it is absent).
"""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

from sdprep.align import AlignConfig, align_city
from sdprep.raster import RasterConfig, rasterize
from sdprep.records import AlignmentRecord

AV2_CITIES = ("PIT", "MIA")
NUSCENES_MAPS = ("boston-seaport", "singapore-onenorth")
NUSCENES_SCENES = ("scene-0061", "scene-0103", "scene-0553", "scene-0655", "scene-0757")


def av2_root(shared: Path, root: Path, *, split: str = "train", refine: bool = True) -> Path:
    """``root/dataroot/<split>/<log_id>``: links to the real av2 logs; their SD roads aligned in ``align``."""
    folder = root / "dataroot" / split
    folder.mkdir(parents=True)
    for log in sorted((shared / "av2").iterdir()):
        if (log / "city_SE3_egovehicle.feather").is_file():
            (folder / log.name).symlink_to(log.resolve(), target_is_directory=True)
    for city in AV2_CITIES:
        align_city(
            AlignConfig(
                dataset="av2",
                city=city,
                dataroot=root / "dataroot",
                osm=shared / "osm" / f"av2_{city}_sd.osm.gz",
                out=root / "align",
                refine=refine,
            )
        )
    return root


def nuscenes_root(shared: Path, root: Path, *, refine: bool = True) -> dict[str, AlignmentRecord]:
    """``root/dataroot``: the real nuScenes excerpts (v1.0-mini tables, map expansion); ``root/split.json``
    names their scenes as the split ``all``; the real OSM of both maps aligned in ``root/align`` (with
    the default local correction under ``refine``, as users run it). Returns each map's record.
    """
    src = shared / "nuscenes-real-subset"
    shutil.copytree(src / "v1.0-mini", root / "dataroot" / "v1.0-mini")
    (root / "dataroot" / "maps" / "expansion").mkdir(parents=True)
    for png in (src / "maps").glob("*.png"):
        shutil.copy(png, root / "dataroot" / "maps" / png.name)
    for name in NUSCENES_MAPS:
        with gzip.open(src / "maps" / "expansion" / f"{name}.json.gz") as fh:
            (root / "dataroot" / "maps" / "expansion" / f"{name}.json").write_bytes(fh.read())
    (root / "split.json").write_text(json.dumps({"all": list(NUSCENES_SCENES)}))
    return {
        name: align_city(
            AlignConfig(
                dataset="nuscenes",
                city=name,
                dataroot=root / "dataroot",
                osm=src / f"{name}.osm.gz",
                out=root / "align",
                refine=refine,
            )
        ).record
        for name in NUSCENES_MAPS
    }


def nuscenes_store(root: Path, store: Path, align_dir: Path | None = None, **options: object) -> Path:
    """The store of the split ``all`` of :func:`nuscenes_root`'s dataroot ``root`` (no camera cache).

    ``align_dir``: another align folder than ``root/align`` (a moved copy); ``options``: more
    :class:`RasterConfig` fields (``sd_margin_px``, ...).
    """
    rasterize(
        RasterConfig(
            dataset="nuscenes",
            dataroot=root / "dataroot",
            align_dir=align_dir or root / "align",
            store=store,
            split="all",
            version="v1.0-mini",
            split_file=root / "split.json",
            camera_cache=False,
            **options,  # type: ignore[arg-type]
        )
    )
    return store


def av2_store(root: Path, store: Path, align_dir: Path | None = None) -> Path:
    """The store of the split ``train`` of :func:`av2_root`'s dataroot ``root``, every 20th frame."""
    rasterize(
        RasterConfig(
            dataset="av2",
            dataroot=root / "dataroot",
            align_dir=align_dir or root / "align",
            store=store,
            split="train",
            version=None,
            frame_stride=20,
        )
    )
    return store
