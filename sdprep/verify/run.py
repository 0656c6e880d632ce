"""``sdprep verify``: integrity of a store, alignment / coverage metrics, overlay PNGs, verify.json.

Exit status (CLI): 0 when every check passes, 1 when one fails (each printed with the measured value
and the threshold), 2 when the store cannot be used at all. Metrics are computed on a seeded random
subset of samples (``metric_samples``), so tens of thousands of samples take seconds; only the
``samples`` asked for are drawn.
"""

from __future__ import annotations

import datetime as dt
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sdprep import __version__
from sdprep.atomic import write_json_atomic
from sdprep.errors import SchemaError
from sdprep.frames.tile import DISTANCE_BANDS_M
from sdprep.schema import validate
from sdprep.store.zarr_store import tile_spec
from sdprep.verify.metrics import ROAD_CHANNELS, BandAccumulator, accumulate


@dataclass(frozen=True)
class Thresholds:
    """What a passing store must measure (defaults documented in docs/verify.md)."""

    max_centre_offset_m: float = 1.5
    max_centre_offset_p90_m: float = 3.0
    min_gt_centre_covered: float = 0.6
    min_sd_on_road: float = 0.6
    max_residual_m: float = 1.0
    max_empty_fraction: float = 0.2


@dataclass
class Check:
    """One named check: passed?, the measured value, the threshold, in words."""

    name: str
    passed: bool
    value: Any
    threshold: str

    def line(self) -> str:
        """``FAIL name: measured X (threshold Y)``."""
        return f"{'ok  ' if self.passed else 'FAIL'} {self.name}: {self.value} ({self.threshold})"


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


def integrity(
    root: Any, manifest: dict[str, Any], done: NDArray[np.bool_], checks: list[Check]
) -> dict[str, Any]:
    """Shapes, dtypes, done flags, duplicate tokens, non-finite poses, empty tiles."""
    n = manifest["n_samples"]
    tile = tile_spec(manifest)
    m = manifest["sd_margin_px"]
    expect = {
        "sd": ((n, len(manifest["sd_channels"]), tile.height_px + 2 * m, tile.width_px + 2 * m), "uint8"),
        "gt": ((n, len(manifest["gt_channels"]), *tile.shape), "uint8"),
        "pose": ((n, 3), "float64"),
        "timestamp_us": ((n,), "int64"),
        "done": ((n,), "bool"),
        "sample_token": ((n,), None),
        "city": ((n,), None),
    }
    bad_shape = []
    for name, (shape, dtype) in expect.items():
        if name not in root:
            bad_shape.append(f"{name} missing")
            continue
        arr = root[name]
        if tuple(arr.shape) != shape or (dtype is not None and str(arr.dtype) != dtype):
            bad_shape.append(f"{name} {tuple(arr.shape)} {arr.dtype}, expected {shape} {dtype or 'str'}")
    checks.append(
        Check(
            "shapes and dtypes",
            not bad_shape,
            "; ".join(bad_shape) or "as the manifest says",
            "every array of SPEC section 6",
        )
    )
    checks.append(
        Check(
            "done flags",
            bool(done.all()),
            f"{int((~done).sum())} of {n} samples not done",
            "all True (run rasterize --resume)",
        )
    )
    tokens = [str(t) for t in root["sample_token"][:].tolist()]
    dup = int(len(tokens) - len(set(tokens)))
    checks.append(Check("duplicate sample tokens", dup == 0, dup, "0"))
    pose = np.asarray(root["pose"][:])
    nonfinite = int((~np.isfinite(pose)).any(axis=1).sum())
    checks.append(Check("non-finite poses", nonfinite == 0, nonfinite, "0"))
    empty = np.asarray(root["empty_gt"][:]) if "empty_gt" in root else np.zeros(n, bool)
    frac = float(empty[done].mean()) if done.any() else 0.0
    return {
        "n_samples": n,
        "not_done": int((~done).sum()),
        "duplicate_tokens": dup,
        "nonfinite_poses": nonfinite,
        "empty_gt_tiles": int(empty.sum()),
        "empty_gt_fraction": frac,
        "shape_errors": bad_shape,
    }


def verify_store(
    store: Path,
    out: Path,
    samples: int = 8,
    metric_samples: int = 500,
    thresholds: Thresholds | None = None,
    seed: int = 0,
    draw: bool = True,
) -> VerifyReport:
    """Check ``store``; write ``out/verify.json`` and, with ``draw``, the PNGs."""
    from sdprep.store.zarr_store import open_store, read_done

    th = thresholds or Thresholds()
    checks: list[Check] = []
    try:
        root = open_store(store)
        manifest = dict(root.attrs["sdprep"])
        checks.append(Check("manifest schema", True, "valid", "schemas/store.schema.json"))
    except SchemaError as exc:
        import zarr

        root = zarr.open_group(str(store), mode="r", zarr_format=3)
        attrs: Any = root.attrs
        manifest = dict(attrs["sdprep"])
        checks.append(Check("manifest schema", False, str(exc), "schemas/store.schema.json"))
    tile = tile_spec(manifest)
    done = read_done(root)
    integ = integrity(root, manifest, done, checks)
    frac = integ["empty_gt_fraction"]
    checks.append(
        Check(
            "empty GT tiles",
            frac <= th.max_empty_fraction,
            f"{frac:.1%} of done samples",
            f"<= {th.max_empty_fraction:.0%} (poses off the HD map)",
        )
    )

    cities = [str(c) for c in root["city"][:].tolist()]
    rng = np.random.default_rng(seed)
    candidates = np.flatnonzero(done)
    pick: Any = (
        np.sort(rng.choice(candidates, min(metric_samples, len(candidates)), replace=False))
        if len(candidates)
        else []
    )
    gt_names = manifest["gt_channels"]
    road_idx = [gt_names.index(c) for c in ROAD_CHANNELS[manifest["dataset"]] if c in gt_names]
    sd_idx = manifest["sd_channels"].index("road") if "road" in manifest["sd_channels"] else None
    m = manifest["sd_margin_px"]
    acc: dict[str, list[BandAccumulator]] = {}
    bad_values: list[int] = []
    unreadable: list[int] = []
    for i in pick:
        try:
            gt = np.asarray(root["gt"][int(i)])
            sd = np.asarray(root["sd"][int(i)])
        except Exception:  # noqa: BLE001 - a corrupt chunk is a finding, not a crash
            unreadable.append(int(i))
            continue
        if gt.max(initial=0) > 1 or sd.max(initial=0) > 1:
            bad_values.append(int(i))
        sd_core = sd[:, m : m + tile.height_px, m : m + tile.width_px]
        sd_road = np.asarray(sd_core[sd_idx] > 0 if sd_idx is not None else sd_core.any(axis=0), dtype=bool)
        gt_road = np.asarray(gt[road_idx].any(axis=0), dtype=bool)
        city = str(cities[i])
        accumulate(
            acc.setdefault(city, [BandAccumulator() for _ in DISTANCE_BANDS_M]), sd_road, gt_road, tile
        )
    checks.append(
        Check(
            "readable chunks",
            not unreadable,
            f"{len(unreadable)} of {len(pick)} sampled unreadable"
            + (f" (e.g. sample {unreadable[0]})" if unreadable else ""),
            "0",
        )
    )
    checks.append(
        Check("value range 0/1", not bad_values, f"{len(bad_values)} sampled tiles outside 0/1", "0")
    )

    per_city: dict[str, Any] = {}
    for city, bands in sorted(acc.items()):
        total = BandAccumulator()
        for b in bands:
            total.sd_pixels += b.sd_pixels
            total.sd_on_road += b.sd_on_road
            total.centre_pixels += b.centre_pixels
            total.centre_covered += b.centre_covered
            total.offsets.extend(b.offsets)
        res = total.result()
        rec = manifest["alignments"].get(city)
        per_city[city] = {
            "all": res,
            "bands": {
                f"{int(lo)}-{int(hi)}m": b.result()
                for (lo, hi), b in zip(DISTANCE_BANDS_M, bands, strict=True)
            },
            "alignment": None
            if rec is None
            else {
                k: rec[k] for k in ("method", "scale", "refinement", "residual_before_m", "residual_after_m")
            },
        }
        _city_checks(checks, city, res, rec, th)

    document = {
        "schema_version": 1,
        "sdprep_version": __version__,
        "created": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "store": str(Path(store).resolve()),
        "config_hash": manifest.get("config_hash", ""),
        "metric_samples": len(pick),
        "thresholds": asdict(th),
        "integrity": {**integ, "unreadable_samples": unreadable, "out_of_range_samples": bad_values},
        "cities": per_city,
        "checks": [
            {"name": c.name, "passed": c.passed, "value": str(c.value), "threshold": c.threshold}
            for c in checks
        ],
        "passed": all(c.passed for c in checks),
        "figures": [],
    }
    report = VerifyReport(document, checks)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if draw:
        from sdprep.verify.figures import draw_all

        report.figures = draw_all(root, manifest, out, samples, done, seed)
        document["figures"] = [str(p.relative_to(out)) for p in report.figures]
    validate("verify", document, source="verify.json")
    write_json_atomic(out / "verify.json", document)
    return report


def _city_checks(
    checks: list[Check], city: str, res: dict[str, Any], rec: dict[str, Any] | None, th: Thresholds
) -> None:
    off = res["sd_centre_offset_median_m"]
    checks.append(
        Check(
            f"{city}: SD centreline offset from the GT road centre (median)",
            off is not None and off <= th.max_centre_offset_m,
            "no SD pixel near a GT road" if off is None else f"{off:.2f} m",
            f"<= {th.max_centre_offset_m} m",
        )
    )
    p90 = res["sd_centre_offset_p90_m"]
    checks.append(
        Check(
            f"{city}: SD centreline offset from the GT road centre (p90)",
            p90 is not None and p90 <= th.max_centre_offset_p90_m,
            "no SD pixel near a GT road" if p90 is None else f"{p90:.2f} m",
            f"<= {th.max_centre_offset_p90_m} m (an offset along some roads only shows here)",
        )
    )
    cov = res["gt_centre_covered"]
    checks.append(
        Check(
            f"{city}: GT road centre within 3 m of an SD road",
            cov is not None and cov >= th.min_gt_centre_covered,
            "n/a" if cov is None else f"{cov:.1%}",
            f">= {th.min_gt_centre_covered:.0%}",
        )
    )
    on = res["sd_on_road"]
    checks.append(
        Check(
            f"{city}: SD road pixels on GT road",
            on is not None and on >= th.min_sd_on_road,
            "n/a" if on is None else f"{on:.1%}",
            f">= {th.min_sd_on_road:.0%}",
        )
    )
    if rec is not None:
        med = rec["residual_after_m"]["median"]
        ok = med is not None and not math.isnan(med) and med <= th.max_residual_m
        checks.append(
            Check(
                f"{city}: alignment residual (median, from the manifest)",
                ok,
                "n/a" if med is None else f"{med:.2f} m",
                f"<= {th.max_residual_m} m",
            )
        )
