"""docs/figures/model_predictions.png: held-out predictions of sd_only, concat and lss beside the GT.

Usage: python docs/figures/make_model_figure.py WORKDIR [--sample K]
WORKDIR is an ``bench/experiment_miniature.py --workdir`` folder holding ``mini_val.zarr`` and one
run folder per variant (the newest run of each is drawn). Each panel is the 400 m x 96 m tile,
forward to the right and the ego's left at the top (the store's rows flipped for display), with the
distance bands' edges at |x| = 50, 100, 150 m.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
import torch

from sdprep.bev.dataset import StoreDataset
from sdprep.bev.train import load_checkpoint
from sdprep.store import open_store

COLOURS = {  # BGR per GT class, painted in this order
    "road_segment": (90, 90, 90),
    "lane": (150, 150, 150),
    "lane_divider": (255, 255, 255),
    "road_divider": (0, 215, 255),
}


def paint(masks: np.ndarray, names: list[str]) -> np.ndarray:
    """(C, H, W) 0/1 -> BGR image, flipped so the ego's left is up."""
    img = np.full((*masks.shape[1:], 3), 25, np.uint8)
    for name in COLOURS:
        if name in names:
            img[masks[names.index(name)] > 0] = COLOURS[name]
    return img[::-1]


def panel(img: np.ndarray, title: str, scale: int = 2) -> np.ndarray:
    """Scaled, with band edges and a title bar."""
    big = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    for x in (50, 100, 150, 250, 300, 350):  # columns at x = -150 ... 150 m
        cv2.line(big, (x * scale, 0), (x * scale, big.shape[0]), (60, 60, 200), 1)
    ego = (200 * scale, 48 * scale)  # the ego, heading forward (+x, to the right)
    cv2.arrowedLine(big, (ego[0] - 10, ego[1]), (ego[0] + 12, ego[1]), (0, 0, 255), 2, tipLength=0.5)
    bar = np.full((22, big.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, big])


def newest(workdir: Path, variant: str) -> Path | None:
    """The most recent checkpoint of ``variant`` under ``workdir``."""
    runs = sorted(workdir.glob(f"{variant}-w*/checkpoint.pt"), key=lambda p: p.stat().st_mtime)
    return runs[-1] if runs else None


def main() -> None:
    """Draw the figure."""
    parser = argparse.ArgumentParser()
    parser.add_argument("workdir", type=Path)
    parser.add_argument("--sample", type=int, default=25)
    parser.add_argument("--out", type=Path, default=Path(__file__).with_name("model_predictions.png"))
    args = parser.parse_args()
    store = args.workdir / "mini_val.zarr"
    plain = StoreDataset(store, cameras=True)
    item = plain[args.sample]
    manifest = open_store(store).manifest
    names = list(manifest.gt_channels)
    sd = item["sd"].numpy().max(axis=0)
    sd_img = np.full((*sd.shape, 3), 25, np.uint8)
    sd_img[sd > 0] = (80, 200, 80)
    rows = [
        panel(sd_img[::-1], f"SD input (OSM, {len(manifest.sd_channels)} class channels merged)"),
        panel(paint(item["gt"].numpy(), names), "GT: road_segment, lane, lane_divider (white), road_divider"),
    ]
    batch = {k: v[None] for k, v in item.items()}
    for variant in ("sd_only", "concat", "lss"):
        ckpt = newest(args.workdir, variant)
        if ckpt is None:
            continue
        model = load_checkpoint(ckpt).eval()
        with torch.no_grad():
            pred = (torch.sigmoid(model(batch))[0] > 0.5).numpy()
        rows.append(panel(paint(pred, names), f"{variant} ({ckpt.parent.name})"))
    sheet = np.concatenate([np.concatenate([r, np.full((6, r.shape[1], 3), 255, np.uint8)]) for r in rows])
    cv2.imwrite(str(args.out), sheet)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
