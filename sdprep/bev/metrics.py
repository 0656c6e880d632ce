"""IoU per class and per distance band (the paper's tables), accumulated over batches."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from sdprep.frames.tile import DISTANCE_BANDS_M


@dataclass
class IouMeter:
    """Intersections and unions per (class, band) of thresholded logits against GT."""

    classes: list[str]
    column_x_m: np.ndarray  # (W,) ego x of each column centre
    inter: np.ndarray = field(init=False)
    union: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.inter = np.zeros((len(self.classes), len(DISTANCE_BANDS_M)))
        self.union = np.zeros_like(self.inter)
        x = np.abs(self.column_x_m)
        self._bands = [torch.from_numpy((x >= lo) & (x < hi)) for lo, hi in DISTANCE_BANDS_M]

    def update(self, logits: torch.Tensor, gt: torch.Tensor) -> None:
        """Add a batch: logits (B, N, H, W), gt (B, N, H, W) 0/1."""
        pred = logits.detach() > 0
        truth = gt.bool()
        for b, cols in enumerate(self._bands):
            p, t = pred[..., cols], truth[..., cols]
            self.inter[:, b] += (p & t).sum(dim=(0, 2, 3)).cpu().numpy()
            self.union[:, b] += (p | t).sum(dim=(0, 2, 3)).cpu().numpy()

    def table(self) -> dict[str, dict[str, float | None]]:
        """{class: {band: IoU, 'all': IoU}} plus 'mean' (None where a band has no pixel)."""
        out: dict[str, dict[str, float | None]] = {}
        names = [f"{int(lo)}-{int(hi)}m" for lo, hi in DISTANCE_BANDS_M]
        for c, cls in enumerate(self.classes):
            row: dict[str, float | None] = {
                n: (float(self.inter[c, b] / self.union[c, b]) if self.union[c, b] else None)
                for b, n in enumerate(names)
            }
            u = self.union[c].sum()
            row["all"] = float(self.inter[c].sum() / u) if u else None
            out[cls] = row
        mean: dict[str, float | None] = {}
        for key in [*names, "all"]:
            vals = [v for c in self.classes if (v := out[c][key]) is not None]
            mean[key] = float(np.mean(vals)) if vals else None
        out["mean"] = mean
        return out


def format_table(table: dict[str, dict[str, float | None]]) -> str:
    """The paper's layout: rows = classes (+ mean), columns = distance bands and all."""
    cols = list(next(iter(table.values())).keys())
    lines = [f"{'IoU':<16}" + "".join(f"{c:>10}" for c in cols)]

    def cell(v: float | None) -> str:
        return f"{'-' if v is None else f'{100 * v:.1f}':>10}"

    for cls, row in table.items():
        lines.append(f"{cls:<16}" + "".join(cell(row[c]) for c in cols))
    return "\n".join(lines)
