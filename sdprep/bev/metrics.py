"""IoU per class and per distance band (the paper's tables), accumulated over batches."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np
import torch

from sdprep.frames.tile import DISTANCE_BANDS_M

BAND_NAMES: Final[tuple[str, ...]] = tuple(f"{int(lo)}-{int(hi)}m" for lo, hi in DISTANCE_BANDS_M)
ALL_BAND: Final = "all"  # every band together: the sums of the bands' intersections and unions

# {class: {band: {"intersection": pixels, "union": pixels}}}, bands BAND_NAMES and "all"
Counts = dict[str, dict[str, dict[str, int]]]
Table = dict[str, dict[str, float | None]]


@dataclass
class IouMeter:
    """Intersection and union pixel counts per (class, band) of thresholded logits against GT."""

    classes: list[str]
    column_x_m: np.ndarray  # (W,) ego x of each column centre
    inter: np.ndarray = field(init=False)  # (classes, bands) int64 pixels
    union: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.inter = np.zeros((len(self.classes), len(DISTANCE_BANDS_M)), dtype=np.int64)
        self.union = np.zeros_like(self.inter)
        x = np.abs(self.column_x_m)
        self._bands = [torch.from_numpy((x >= lo) & (x < hi)) for lo, hi in DISTANCE_BANDS_M]

    def update(self, logits: torch.Tensor, gt: torch.Tensor) -> None:
        """Add a batch: logits (B, N, H, W), gt (B, N, H, W) 0/1."""
        pred = logits.detach() > 0
        truth = gt.bool()
        for b, cols in enumerate(self._bands):
            cols = cols.to(pred.device)
            p, t = pred[..., cols], truth[..., cols]
            self.inter[:, b] += (p & t).sum(dim=(0, 2, 3)).cpu().numpy()
            self.union[:, b] += (p | t).sum(dim=(0, 2, 3)).cpu().numpy()

    def counts(self) -> Counts:
        """The raw pixel counts, as evaluate's JSON holds them (:func:`counts_doc`)."""
        return counts_doc(self.classes, self.inter, self.union)

    def table(self) -> Table:
        """{class: {band: IoU, 'all': IoU}} plus 'mean' (None where a band has no pixel)."""
        return iou_table(self.counts())


def counts_doc(classes: list[str], inter: np.ndarray, union: np.ndarray) -> Counts:
    """{class: {band: {"intersection", "union"}}} from (classes, bands) count arrays, with "all" added."""
    out: Counts = {}
    for c, cls in enumerate(classes):
        row = {
            name: {"intersection": int(inter[c, b]), "union": int(union[c, b])}
            for b, name in enumerate(BAND_NAMES)
        }
        row[ALL_BAND] = {"intersection": int(inter[c].sum()), "union": int(union[c].sum())}
        out[cls] = row
    return out


def iou_table(counts: Counts) -> Table:
    """The IoU table of pixel counts (the paper's tables).

    Intersection / union per class and band (None where the union is empty), and the "mean" row over
    the classes that have pixels in that band.
    """
    out: Table = {
        cls: {band: (c["intersection"] / c["union"] if c["union"] else None) for band, c in row.items()}
        for cls, row in counts.items()
    }
    mean: dict[str, float | None] = {}
    for band in [*BAND_NAMES, ALL_BAND]:
        vals = [v for cls in counts if (v := out[cls][band]) is not None]
        mean[band] = float(np.mean(vals)) if vals else None
    out["mean"] = mean
    return out


def add_counts(a: Counts, b: Counts) -> Counts:
    """The sum of two count tables of the same classes and bands (integers: exact)."""
    return {
        cls: {band: {k: a[cls][band][k] + b[cls][band][k] for k in ("intersection", "union")} for band in row}
        for cls, row in a.items()
    }


def format_table(table: Table) -> str:
    """The paper's layout: rows = classes (+ mean), columns = distance bands and all."""
    cols = list(next(iter(table.values())).keys())
    lines = [f"{'IoU':<16}" + "".join(f"{c:>10}" for c in cols)]

    def cell(v: float | None) -> str:
        return f"{'-' if v is None else f'{100 * v:.1f}':>10}"

    for cls, row in table.items():
        lines.append(f"{cls:<16}" + "".join(cell(row[c]) for c in cols))
    return "\n".join(lines)
