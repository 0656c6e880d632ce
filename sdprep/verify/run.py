"""``sdprep verify``: integrity of a store, alignment / coverage metrics, overlay PNGs, verify.json.

Exit status (CLI): 0 when every check passes, 1 when one fails (each printed with the measured value
and the threshold), 2 when the store cannot be used at all. Metrics are computed on a seeded random
subset of samples (``metric_samples``), so tens of thousands of samples take seconds; only the
``samples`` asked for are drawn. A store whose manifest breaks its schema gets one failed check,
``manifest schema``: every other check reads the manifest.

The steps: :func:`integrity` (arrays against the manifest), :func:`measure` (the sampled tiles),
:func:`city_reports` (per-city metrics and checks), then verify.json and the figures.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdprep import __version__
from sdprep.align.pipeline import divider_line
from sdprep.atomic import write_json_atomic
from sdprep.core.arrays import CITY, DONE, EMPTY_GT, GT, POSE, SAMPLE_TOKEN, SD, TIMESTAMP_US
from sdprep.errors import SchemaError
from sdprep.frames.tile import DISTANCE_BANDS_M
from sdprep.records import AlignmentRecord, DividerOffsets, StoreManifest
from sdprep.schema import validate
from sdprep.store.location import StoreLocation
from sdprep.store.zarr_store import open_store, read_done
from sdprep.verify.checks import DRAWN_SAMPLES, METRIC_SAMPLES, Check, Thresholds, city_checks
from sdprep.verify.figures import draw_all
from sdprep.verify.metrics import BandAccumulator, accumulate, band_accumulators, road_channel_indices

STORE_SCHEMA = "schemas/store.schema.json"
#: Samples whose cameras ``verify`` draws (``cameras/cameras_<index>.png``), at most ``--samples``.
CAMERA_SHEETS = 3


@dataclass
class VerifyReport:
    """verify.json as an object, plus the figures written."""

    document: dict[str, Any]
    checks: list[Check]
    figures: list[Path] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Every check passed."""
        return all(c.passed for c in self.checks)

    def info_lines(self) -> list[str]:
        """Per city: the shift estimate (map frame) and the road-divider measure of its alignment record."""
        lines = []
        for city, doc in self.document["cities"].items():
            xy = doc["all"].get("sd_shift_xy_m")
            if xy is not None:
                lines.append(
                    f"info {city}: SD roads -> GT road centres: dx {xy[0]:+.2f} m, dy {xy[1]:+.2f} m "
                    f"(map frame; {doc['all']['sd_shift_pixels']} pixels)"
                )
            divider = (doc["alignment"] or {}).get("divider_offset_m")
            if divider is not None:
                lines.append(
                    f"info {city}: {divider_line(DividerOffsets.from_dict(divider))} (alignment record)"
                )
        return lines


@dataclass(frozen=True)
class Integrity:
    """What the whole-array checks found (verify.json ``integrity``, without the sampled findings)."""

    n_samples: int
    not_done: int
    duplicate_tokens: int
    nonfinite_poses: int
    empty_gt_tiles: int
    empty_gt_fraction: float
    shape_errors: list[str]


@dataclass
class Measurements:
    """What the sampled tiles measured: per city, one accumulator per distance band; bad samples."""

    n_sampled: int
    bands: dict[str, list[BandAccumulator]] = field(default_factory=dict)
    unreadable: list[int] = field(default_factory=list)
    out_of_range: list[int] = field(default_factory=list)


def expected_arrays(manifest: StoreManifest) -> dict[str, tuple[tuple[int, ...], str | None]]:
    """Name -> (shape, dtype; None for str) of every array of docs/contract.md section 6."""
    n = manifest.n_samples
    return {
        SD: ((n, len(manifest.sd_channels), *manifest.sd_tile.shape), "uint8"),
        GT: ((n, len(manifest.gt_channels), *manifest.tile.shape), "uint8"),
        POSE: ((n, 3), "float64"),
        TIMESTAMP_US: ((n,), "int64"),
        DONE: ((n,), "bool"),
        SAMPLE_TOKEN: ((n,), None),
        CITY: ((n,), None),
    }


def shape_errors(root: Any, manifest: StoreManifest) -> list[str]:
    """One line per array that is missing or whose shape / dtype is not what the manifest says."""
    bad = []
    for name, (shape, dtype) in expected_arrays(manifest).items():
        if name not in root:
            bad.append(f"{name} missing")
            continue
        arr = root[name]
        if tuple(arr.shape) != shape or (dtype is not None and str(arr.dtype) != dtype):
            bad.append(f"{name} {tuple(arr.shape)} {arr.dtype}, expected {shape} {dtype or 'str'}")
    return bad


def integrity(root: Any, manifest: StoreManifest, done: NDArray[np.bool_]) -> tuple[Integrity, list[Check]]:
    """Shapes, dtypes, done flags, duplicate tokens, non-finite poses, empty tiles; and their checks."""
    n = manifest.n_samples
    bad_shape = shape_errors(root, manifest)
    tokens = [str(t) for t in root[SAMPLE_TOKEN][:].tolist()]
    dup = int(len(tokens) - len(set(tokens)))
    pose = np.asarray(root[POSE][:])
    nonfinite = int((~np.isfinite(pose)).any(axis=1).sum())
    empty = np.asarray(root[EMPTY_GT][:]) if EMPTY_GT in root else np.zeros(n, bool)
    not_done = int((~done).sum())
    checks = [
        Check(
            "shapes and dtypes",
            not bad_shape,
            "; ".join(bad_shape) or "as the manifest says",
            "every array of docs/contract.md section 6",
        ),
        Check(
            "done flags",
            not_done == 0,
            f"{not_done} of {n} samples not done",
            "all True (run rasterize --resume)",
        ),
        Check("duplicate sample tokens", dup == 0, dup, "0"),
        Check("non-finite poses", nonfinite == 0, nonfinite, "0"),
    ]
    frac = float(empty[done].mean()) if done.any() else 0.0
    return Integrity(n, not_done, dup, nonfinite, int(empty.sum()), frac, bad_shape), checks


def empty_gt_check(integ: Integrity, th: Thresholds) -> Check:
    """The share of done samples whose GT tile is empty (poses off the HD map)."""
    frac = integ.empty_gt_fraction
    return Check(
        "empty GT tiles",
        frac <= th.max_empty_fraction,
        f"{frac:.1%} of done samples",
        f"<= {th.max_empty_fraction:.0%} (poses off the HD map)",
    )


def metric_picks(done: NDArray[np.bool_], metric_samples: int, seed: int) -> NDArray[np.int64]:
    """The sorted indices of up to ``metric_samples`` done samples, drawn with ``seed``."""
    candidates = np.flatnonzero(done)
    if not len(candidates):
        return np.zeros(0, np.int64)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(candidates, min(metric_samples, len(candidates)), replace=False))


def measure(root: Any, manifest: StoreManifest, picks: NDArray[np.int64]) -> Measurements:
    """Accumulate the metrics of the ``picks`` samples per city; note unreadable / non-0/1 tiles.

    The SD road is the ``road`` channel where the store has one, else any SD channel; the GT road is
    any road-surface channel. SD tiles are cut to the GT grid (the margin dropped).
    """
    tile = manifest.tile
    road_idx = road_channel_indices(manifest)
    sd_idx = manifest.sd_channel_index("road")
    m = manifest.sd_margin_px
    cities = [str(c) for c in root[CITY][:].tolist()]
    poses = np.asarray(root[POSE][:])
    found = Measurements(len(picks))
    for i in (int(p) for p in picks):
        try:
            gt = np.asarray(root[GT][i])
            sd = np.asarray(root[SD][i])
        except Exception:  # noqa: BLE001 - a corrupt chunk is a finding, not a crash
            found.unreadable.append(i)
            continue
        if gt.max(initial=0) > 1 or sd.max(initial=0) > 1:
            found.out_of_range.append(i)
        sd_core = sd[:, m : m + tile.height_px, m : m + tile.width_px]
        sd_road = np.asarray(sd_core[sd_idx] > 0 if sd_idx is not None else sd_core.any(axis=0), dtype=bool)
        gt_road = np.asarray(gt[road_idx].any(axis=0), dtype=bool)
        yaw = float(poses[i, 2])
        accumulate(found.bands.setdefault(cities[i], band_accumulators()), sd_road, gt_road, tile, yaw)
    return found


def tile_checks(found: Measurements) -> list[Check]:
    """Readable chunks and 0/1 values of the sampled tiles."""
    bad = found.unreadable
    return [
        Check(
            "readable chunks",
            not bad,
            f"{len(bad)} of {found.n_sampled} sampled unreadable"
            + (f" (e.g. sample {bad[0]})" if bad else ""),
            "0",
        ),
        Check(
            "value range 0/1",
            not found.out_of_range,
            f"{len(found.out_of_range)} sampled tiles outside 0/1",
            "0",
        ),
    ]


def alignment_summary(rec: AlignmentRecord) -> dict[str, Any]:
    """The part of a city's alignment record that verify.json repeats (record field names)."""
    return {
        "method": rec.method,
        "scale": rec.projection_k,
        "refinement": rec.refinement.to_dict(),
        "residual_before_m": rec.residual_before_m.to_dict(),
        "residual_after_m": rec.residual_after_m.to_dict(),
        "divider_offset_m": None if rec.divider_offset_m is None else rec.divider_offset_m.to_dict(),
    }


def city_reports(
    found: Measurements, manifest: StoreManifest, th: Thresholds
) -> tuple[dict[str, Any], list[Check]]:
    """verify.json ``cities`` (pooled and per-band metrics, the alignment) and the cities' checks."""
    per_city: dict[str, Any] = {}
    checks: list[Check] = []
    for city, bands in sorted(found.bands.items()):
        pooled = BandAccumulator.pooled(bands).result()
        rec = manifest.alignments.get(city)
        per_city[city] = {
            "all": pooled,
            "bands": {
                f"{int(lo)}-{int(hi)}m": b.result()
                for (lo, hi), b in zip(DISTANCE_BANDS_M, bands, strict=True)
            },
            "alignment": None if rec is None else alignment_summary(rec),
        }
        checks.extend(city_checks(city, pooled, None if rec is None else rec.residual_after_m, th))
    return per_city, checks


def report_document(
    store: StoreLocation,
    th: Thresholds,
    checks: list[Check],
    *,
    config_hash: str = "",
    metric_samples: int = 0,
    integrity: dict[str, Any] | None = None,
    cities: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """verify.json without its figures (``integrity`` None: the manifest was unreadable)."""
    return {
        "schema_version": 1,
        "sdprep_version": __version__,
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "store": store.resolved(),
        "config_hash": config_hash,
        "metric_samples": metric_samples,
        "thresholds": asdict(th),
        "integrity": integrity,
        "cities": cities or {},
        "checks": [c.to_dict() for c in checks],
        "passed": all(c.passed for c in checks),
        "figures": [],
    }


def write_report(out: Path, report: VerifyReport) -> VerifyReport:
    """Validate ``report``'s document and write it to ``out/verify.json``."""
    validate("verify", report.document, source="verify.json")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "verify.json", report.document)
    return report


def verify_store(
    store: str | Path,
    out: Path,
    samples: int = DRAWN_SAMPLES,
    metric_samples: int = METRIC_SAMPLES,
    thresholds: Thresholds | None = None,
    seed: int = 0,
    draw: bool = True,
) -> VerifyReport:
    """Check ``store``; write ``out/verify.json`` and, with ``draw``, the PNGs."""
    th = thresholds or Thresholds()
    out = Path(out)
    loc = StoreLocation.parse(store)
    try:
        root, manifest = open_store(loc)
    except SchemaError as exc:
        failed = Check("manifest schema", False, str(exc), f"{STORE_SCHEMA}; the other checks need it")
        return write_report(out, VerifyReport(report_document(loc, th, [failed]), [failed]))
    done = read_done(root)
    integ, integrity_checks = integrity(root, manifest, done)
    picks = metric_picks(done, metric_samples, seed)
    found = measure(root, manifest, picks)
    per_city, per_city_checks = city_reports(found, manifest, th)

    cameras: dict[str, Any] | None = None
    cam_checks: list[Check] = []
    if manifest.camera_channels:
        # deferred: the camera view reads the store through the torch Dataset (bev/dataset.py); torch is
        # an optional extra, and a store without cameras verifies without it
        from sdprep.verify import camera

        cameras, cam_checks = camera.camera_checks(store, manifest, picks)
    checks = [
        Check("manifest schema", True, "valid", STORE_SCHEMA),
        *integrity_checks,
        empty_gt_check(integ, th),
        *tile_checks(found),
        *per_city_checks,
        *cam_checks,
    ]
    integrity_doc = {
        **asdict(integ),
        "unreadable_samples": found.unreadable,
        "out_of_range_samples": found.out_of_range,
    }
    document = report_document(
        loc,
        th,
        checks,
        config_hash=manifest.config_hash,
        metric_samples=found.n_sampled,
        integrity=integrity_doc,
        cities=per_city,
    )
    if cameras is not None:
        document["cameras"] = cameras
    report = VerifyReport(document, checks)
    if draw:
        out.mkdir(parents=True, exist_ok=True)
        report.figures = draw_all(root, manifest, out, samples, done, seed)
        if cameras is not None and cameras["checked"]:
            cam_picks = metric_picks(done, min(samples, CAMERA_SHEETS), seed).tolist()
            report.figures += camera.camera_sheets(store, manifest, cam_picks, out / "cameras")
        document["figures"] = [str(p.relative_to(out)) for p in report.figures]
    return write_report(out, report)
