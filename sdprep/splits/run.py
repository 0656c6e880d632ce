"""``sdprep split``: the leakage of a split pair, and a geographically disjoint pair written to a file."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sdprep.core.samples import KeyframeTable
from sdprep.datasets import get_adapter
from sdprep.datasets.split_files import SplitDoc, read_lilja, read_split_file, write_split_file
from sdprep.errors import InputFileError
from sdprep.splits.config import SplitConfig
from sdprep.splits.leakage import CityLeakage, disjoint_split, leakage

#: The official pair reported by default, per nuScenes version (av2: its split folders).
DEFAULT_PAIR = {
    "v1.0-mini": ("mini_train", "mini_val"),
    "v1.0-trainval": ("train", "val"),
    None: ("train", "val"),
}


@dataclass
class SplitReport:
    """What the run measured and wrote."""

    reports: list[tuple[str, list[CityLeakage], dict[float, float]]] = field(default_factory=list)
    written: Path | None = None
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        """The tables ``sdprep split`` prints."""
        out: list[str] = []
        for title, cities, total in self.reports:
            radii = list(total)
            out.append(f"leakage of {title}: share of val keyframes within r of a train keyframe")
            head = f"{'city':<26}{'train':>7}{'val':>7}" + "".join(f"{f'<= {r:g} m':>9}" for r in radii)
            out.append(head + f"{'median m':>10}")
            for c in cities:
                out.append(
                    f"{c.city:<26}{c.n_train:>7}{c.n_val:>7}"
                    + "".join(f"{100 * c.within[r]:>8.1f}%" for r in radii)
                    + f"{c.nearest_median_m:>10.1f}"
                )
            n_tr, n_va = sum(c.n_train for c in cities), sum(c.n_val for c in cities)
            out.append(f"{'all':<26}{n_tr:>7}{n_va:>7}" + "".join(f"{100 * total[r]:>8.1f}%" for r in radii))
        if self.written is not None:
            out.append(f"wrote {self.written}")
        return out + self.notes


def _leakage_doc(cities: list[CityLeakage], total: dict[float, float]) -> dict[str, Any]:
    return {
        "radii_m": list(total),
        "all": {f"{r:g}": v for r, v in total.items()},
        "cities": {
            c.city: {
                "n_train": c.n_train,
                "n_val": c.n_val,
                "within": {f"{r:g}": v for r, v in c.within.items()},
                "nearest_median_m": c.nearest_median_m,
            }
            for c in cities
        },
    }


def run_split(cfg: SplitConfig) -> SplitReport:
    """Report the leakage of the pair(s) asked for; write the disjoint (or Lilja) pair to ``cfg.out``."""
    adapter = get_adapter(cfg.dataset)
    version = adapter.record_version(cfg.version)
    table = adapter.keyframe_table(Path(cfg.dataroot), version, cfg.frame_stride)
    rep = SplitReport()
    _official(cfg, version, table, rep)
    if cfg.pair_file is not None:
        doc = read_split_file(cfg.pair_file, dataset=cfg.dataset)
        _report(rep, f"{cfg.pair_file} train / val", table, doc.members("train"), doc.members("val"), cfg)
    lilja = None
    if cfg.lilja:
        splits, unit = read_lilja(list(cfg.lilja))
        if "train" in splits and "val" in splits:
            _report(rep, "Lilja et al. train / val", table, splits["train"], splits["val"], cfg)
        known = set(table.token) | set(table.unit)
        found = sum(e in known for v in splits.values() for e in v)
        rep.notes.append(
            f"Lilja et al.'s files: {', '.join(f'{k} {len(v)}' for k, v in splits.items())} ({unit}s); "
            f"{found} of them are in this dataroot"
        )
        lilja = SplitDoc(
            cfg.dataset, version, unit, splits, {"name": "lilja", "source": ", ".join(map(str, cfg.lilja))}
        )
    if cfg.out is not None:
        doc = lilja if lilja is not None else _disjoint(cfg, version, table, rep)
        if "train" in doc.splits and "val" in doc.splits:
            cities, total = leakage(table, set(doc.splits["train"]), set(doc.splits["val"]), cfg.radii_m)
            doc = SplitDoc(
                doc.dataset,
                doc.version,
                doc.unit,
                doc.splits,
                doc.method,
                doc.dropped,
                _leakage_doc(cities, total),
            )
        write_split_file(cfg.out, doc)
        rep.written = cfg.out
    return rep


def _official(cfg: SplitConfig, version: str | None, table: KeyframeTable, rep: SplitReport) -> None:
    train, val = cfg.train, cfg.val
    default = DEFAULT_PAIR.get(version, ("train", "val"))
    train, val = train or default[0], val or default[1]
    tr = [u for u, s in table.official.items() if s == train]
    va = [u for u, s in table.official.items() if s == val]
    present = set(table.unit)
    tr, va = [u for u in tr if u in present], [u for u in va if u in present]
    if tr and va:
        _report(rep, f"the official {train} / {val}", table, tr, va, cfg)
    elif cfg.train or cfg.val:
        raise InputFileError(
            f"{cfg.dataroot} holds no keyframe of {train if not tr else val}: "
            f"the splits there are {', '.join(sorted(set(table.official.values()) - {''})) or 'none'}"
        )
    else:
        rep.notes.append(f"no official {train} / {val} pair in {cfg.dataroot} to report")


def _report(
    rep: SplitReport, title: str, table: KeyframeTable, train: list[str], val: list[str], cfg: SplitConfig
) -> None:
    cities, total = leakage(table, set(train), set(val), cfg.radii_m)
    rep.reports.append((title, cities, total))


def _disjoint(cfg: SplitConfig, version: str | None, table: KeyframeTable, rep: SplitReport) -> SplitDoc:
    split = disjoint_split(table, cfg.min_distance_m, cfg.val_share, cfg.seed)
    if not split.val:
        raise InputFileError(
            f"{cfg.dataroot}: no city has two or more {table.unit_kind}s, so no val can be held out"
        )
    rep.notes.append(
        "disjoint pair: "
        + ", ".join(
            f"{city} val {100 * split.val_share[city]:.0f} %, dropped {100 * split.dropped_share[city]:.0f} %"
            for city in sorted(split.val_share)
        )
        + f" of the keyframes ({len(split.train)} train, {len(split.val)} val, {len(split.dropped)} dropped "
        f"{table.unit_kind}s; min distance {cfg.min_distance_m:g} m)"
    )
    return SplitDoc(
        cfg.dataset,
        version,
        table.unit_kind,
        {"train": split.train, "val": split.val},
        {
            "name": "geographic",
            "min_distance_m": cfg.min_distance_m,
            "val_share_target": cfg.val_share,
            "seed": cfg.seed,
            "frame_stride": cfg.frame_stride,
        },
        split.dropped,
    )


__all__ = ["SplitReport", "run_split"]
