"""The store manifest of a rasterize run and its config hash (docs/contract.md section 6).

:func:`build_manifest` assembles the :class:`sdprep.records.StoreManifest` of a run from its
configuration, its samples and the alignment records of their cities; :func:`config_hash` hashes
everything in it that shapes a store's bytes. ``--resume`` completes a store only when the hash
matches, so the hash must not change for the same inputs: it is the sha256 of the manifest's JSON
(``sort_keys``) without ``created``, ``sdprep_version``, ``config_hash`` and ``sources``, each
alignment record without ``created`` and ``sdprep_version``, plus ``samples``: the sha256 of the
sample tokens joined by newlines.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

from sdprep import __version__
from sdprep.core.samples import Sample, SampleDigest
from sdprep.datasets.base import get_adapter
from sdprep.osm.classes import ROAD_CLASSES
from sdprep.raster.cameras import CAMERA_INPUT_HW, CAMERA_INTERPOLATION, SCALED_INTERPOLATION
from sdprep.raster.config import RasterConfig
from sdprep.raster.vectors import SHARD_FIELDS, VECTOR_CLASSES
from sdprep.records import AlignmentRecord, CameraCache, SdVectors, SplitFile, StoreManifest, StoreSources

#: The store schema version this code writes (2: the axis convention names docs/contract.md, and
#: the per-sample SD polylines ``sd_vectors``; 1: the stores before, still opened and resumed).
STORE_SCHEMA_VERSION: Final[int] = 2
_AXES: Final[str] = (
    "ego frame x forward, y left; column j covers x in [x_min + j res, x_min + (j+1) res) "
    "(columns grow forward), row i covers y in [y_min + i res, y_min + (i+1) res) (rows grow "
    "to the left); pixel centres at half-integers"
)
# Written into every manifest verbatim and covered by the config hash. A store of schema version 1
# holds an earlier wording (it named a contract file outside the repository); --resume of such a
# store takes the wording from the store itself (build_manifest(like=...)).
AXIS_CONVENTION: Final[str] = f"{_AXES} (docs/contract.md section 3)"
# Manifest keys that say when, by which version and from where a store was made, not what it holds.
UNHASHED_KEYS: Final[tuple[str, ...]] = ("created", "sdprep_version", "config_hash", "sources")
_PLACEHOLDER_HASH: Final[str] = "0" * 64


def build_manifest(
    cfg: RasterConfig,
    samples: SampleDigest | Iterable[Sample],
    alignments: Mapping[str, AlignmentRecord],
    sd_missing: Sequence[str],
    like: StoreManifest | None = None,
) -> StoreManifest:
    """The manifest of a run of ``cfg`` over ``samples`` (store order), with its config hash.

    ``samples``: their :class:`SampleDigest` (or the samples, digested here); ``alignments``: the
    record of each city with one (city order); ``sd_missing``: the cities without.
    ``like``: the manifest of an existing store of schema version 1, to resume it as it was written:
    its schema version and axis wording, no polylines.
    """
    adapter = get_adapter(cfg.dataset)
    digest = samples if isinstance(samples, SampleDigest) else SampleDigest.of(samples)
    channels = digest.camera_channels
    draft = StoreManifest(
        dataset=cfg.dataset,
        version=adapter.record_version(cfg.version),
        split=cfg.split,
        n_samples=digest.n,
        tile=cfg.tile,
        axis_convention=AXIS_CONVENTION if like is None else like.axis_convention,
        sd_channels=tuple(cfg.sd_channels),
        gt_channels=tuple(adapter.gt_channels),
        sd_margin_px=cfg.sd_margin_px,
        line_widths_m={"sd": cfg.sd_width_m, "gt_lines": cfg.divider_width_m},
        osm_class_table=dict(ROAD_CLASSES),
        alignments=dict(alignments),
        sd_missing_cities=tuple(sd_missing),
        camera_channels=channels,
        shard_size=cfg.shard_size,
        frame_stride=cfg.frame_stride,
        config_hash=_PLACEHOLDER_HASH,
        split_file=None if cfg.split_file is None else _split_file(Path(cfg.split_file)),
        sources=StoreSources(
            dataroot=str(Path(cfg.dataroot).resolve()),
            align_dir=None if cfg.align_dir is None else str(Path(cfg.align_dir).resolve()),
        ),
        created=dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        sdprep_version=__version__,
        camera_cache=_camera_cache(cfg, digest.first) if channels and digest.first else None,
        schema_version=STORE_SCHEMA_VERSION if like is None else like.schema_version,
        sd_vectors=_sd_vectors(cfg) if cfg.sd_vectors and like is None else None,
        camera_fit=cfg.camera_fit,
    )
    return replace(draft, config_hash=config_hash(draft, digest.tokens_sha256))


def config_hash(manifest: StoreManifest, tokens_sha256: str) -> str:
    """sha256 over everything that shapes the store's bytes (see the module docstring).

    ``tokens_sha256``: the sha256 of the sample tokens joined by newlines (:class:`SampleDigest`).
    """
    hashed = _hashed(manifest)
    hashed["samples"] = tokens_sha256
    return hashlib.sha256(json.dumps(hashed, sort_keys=True).encode()).hexdigest()


def _hashed(manifest: StoreManifest) -> dict[str, Any]:
    """What :func:`config_hash` hashes of ``manifest``, the samples' digest aside."""
    hashed: dict[str, Any] = {k: v for k, v in manifest.to_dict().items() if k not in UNHASHED_KEYS}
    hashed["alignments"] = {city: rec.content_key() for city, rec in manifest.alignments.items()}
    return hashed


def config_differences(found: StoreManifest, new: StoreManifest, limit: int = 3) -> list[str]:
    """What differs between the hashed content of a store's manifest and a run's, for one error line.

    Entries like ``camera_cache.interpolation "INTER_AREA" vs "INTER_LINEAR+INTER_AREA"`` (nested
    objects one level down; an alignment record as a whole), at most ``limit`` and then how many more;
    none differing: the samples do (another split, split file, stride or dataset tables).
    """
    a, b = _hashed(found), _hashed(new)
    out: list[str] = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if va == vb:
            continue
        if key == "alignments" and isinstance(va, dict) and isinstance(vb, dict):
            cities = sorted(c for c in set(va) | set(vb) if va.get(c) != vb.get(c))
            out += [f"the alignment record of {c} (align was run again?)" for c in cities]
        elif isinstance(va, dict) and isinstance(vb, dict):
            out += [
                f"{key}.{sub} {_brief(va.get(sub))} vs {_brief(vb.get(sub))}"
                for sub in sorted(set(va) | set(vb))
                if va.get(sub) != vb.get(sub)
            ]
        else:
            out.append(f"{key} {_brief(va)} vs {_brief(vb)}")
    if not out:
        return ["the samples (another split, split file, stride or dataset tables)"]
    return out[:limit] + ([f"{len(out) - limit} more"] if len(out) > limit else [])


def _brief(value: Any) -> str:
    text = "absent" if value is None else json.dumps(value, sort_keys=True)
    return text if len(text) <= 60 else text[:57] + "..."


def _camera_cache(cfg: RasterConfig, first: Sample) -> CameraCache | None:
    """The camera cache of ``cfg``'s store (samples with cameras), None with ``--no-camera-cache``.

    By default (``camera_cache`` None) only when the first sample's camera images exist: a dataset
    root without its images (an av2 root of maps and poses only) gets a store without a cache.
    """
    if cfg.camera_cache is False:
        return None
    if cfg.camera_cache is None and missing_camera_image(cfg.dataroot, first) is not None:
        return None
    h, w = CAMERA_INPUT_HW
    resize = SCALED_INTERPOLATION if cfg.camera_decode == "scaled" else CAMERA_INTERPOLATION
    return CameraCache(h, w, resize, cfg.camera_decode, cfg.camera_storage)


def _sd_vectors(cfg: RasterConfig) -> SdVectors:
    """The ``sd_vectors`` entry of a store with polylines: clipped to the SD tile (margin included)."""
    t = cfg.tile.with_margin(cfg.sd_margin_px)
    clip = {"x_min": t.x_min_m, "x_max": t.x_max_m, "y_min": t.y_min_m, "y_max": t.y_max_m}
    return SdVectors(classes=VECTOR_CLASSES, clip_range_m=clip, fields=SHARD_FIELDS)


def missing_camera_image(dataroot: Path, sample: Sample) -> Path | None:
    """The first camera image of ``sample`` absent under ``dataroot``, or None."""
    for cam in sample.cameras:
        path = Path(dataroot) / cam.path
        if cam.path and not path.is_file():
            return path
    return None


def _split_file(path: Path) -> SplitFile:
    return SplitFile(file=str(path), sha256=hashlib.sha256(path.read_bytes()).hexdigest())


__all__ = [
    "AXIS_CONVENTION",
    "STORE_SCHEMA_VERSION",
    "UNHASHED_KEYS",
    "build_manifest",
    "config_differences",
    "config_hash",
    "missing_camera_image",
]
