"""``sdprep verify`` for stores with cameras: is the calibration the model gets right (docs/verify.md).

Everything here goes through :class:`sdprep.bev.dataset.StoreDataset`: the images, intrinsics and
sensor_to_ego of its items (``StoreDataset.calibration`` for the numbers alone), so what is checked
and drawn is what the model is trained on. The projection is the inverse of the model's lift
(``LiftSplat.geometry``: ego = R K^-1 (u, v, 1) d + t, pixel (i + 0.5) at the centre of pixel i):
pixel = K R^T (p - t) / z. The ground is the plane z = 0 of the ego frame (nuScenes' and av2's ego
origins lie on the ground under the rear axle).

Checks (one line each when they fail):

- **camera images**: every camera image of the checked samples reads, as the model reads it (from
  the store's camera cache, else the JPEG under the dataroot): a file missing or damaged, or a cache
  entry missing for a camera the sample has, fails it, naming the first (the calibration checks
  then run on the samples that read);
- **camera intrinsics**: the focal lengths are positive, the horizontal field of view within
  [10, 170] deg, the principal point within the central half of the model's input (a rectified
  camera's lies near the centre; the intrinsics of the full-size image paired with the resized one
  put it far outside, intrinsics scaled twice near a corner);
- **camera extrinsics**: the rotation of sensor_to_ego is a rotation (R^T R = I within 1e-3,
  det +1; last row 0 0 0 1) and the camera is 0.2-4 m above the ground;
- **camera ground ahead**: GT road on the ground 5-30 m ahead of the ego, projected into the
  camera looking most forward, lands in front of it, inside the image and below the horizon for
  >= 50 % of the points (a sensor_to_ego inverted or with axes swapped sends it behind or above).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from sdprep.bev.dataset import IMAGE_MEAN, IMAGE_STD, StoreDataset
from sdprep.errors import SdprepError
from sdprep.raster.cameras import CAMERA_INPUT_HW
from sdprep.records import StoreManifest
from sdprep.store import open_store
from sdprep.verify.checks import Check
from sdprep.verify.metrics import road_channel_indices

#: Camera images with the overlay are drawn at this multiple of the model's input size.
DISPLAY_SCALE: Final[int] = 2
#: Ground points farther than this from the camera are not drawn (they crowd the horizon).
MAX_DRAW_RANGE_M: Final[float] = 80.0
FOV_DEG: Final[tuple[float, float]] = (10.0, 170.0)
CAMERA_HEIGHT_M: Final[tuple[float, float]] = (0.2, 4.0)
AHEAD_X_M: Final[tuple[float, float]] = (5.0, 30.0)
MIN_AHEAD_VISIBLE: Final[float] = 0.5
CALIBRATION_SAMPLES: Final[int] = 50

# overlay per layer, in paint order: colour (RGB 0-1), opacity, and whether it is filled: road
# surfaces are drawn as their outline alone; lines (dividers, boundaries: bands as wide as their
# rasterized width) get a light fill inside a full outline, so that the painted line on the road
# stays visible between the two edges of its band
OVERLAY: Final[tuple[tuple[str, tuple[float, float, float], float, bool], ...]] = (
    ("drivable_area", (0.1, 0.95, 0.2), 1.0, False),
    ("road_segment", (0.1, 0.95, 0.2), 1.0, False),
    ("lane", (0.15, 0.5, 1.0), 1.0, False),
    ("road_boundary", (1.0, 0.55, 0.0), 0.3, True),
    ("lane_divider", (1.0, 1.0, 1.0), 0.25, True),
    ("road_divider", (1.0, 0.85, 0.0), 0.3, True),
)
#: The SD road: its outline alone, drawn first (under the GT).
SD_OVERLAY: Final[tuple[tuple[float, float, float], float, bool]] = ((1.0, 0.05, 0.05), 0.9, False)
Layer = tuple[str, NDArray[np.bool_], tuple[float, float, float], float, bool]


def project(
    points_ego: NDArray[np.float64], intrinsics: NDArray[Any], sensor_to_ego: NDArray[Any]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Ego points (N, 3) -> pixel coordinates (N, 2) of the model's input and depth along the axis (N,).

    The inverse of the model's lift; a point behind the camera has depth <= 0 (its pixel is meaningless).
    """
    rot = np.asarray(sensor_to_ego, np.float64)[:3, :3]
    trans = np.asarray(sensor_to_ego, np.float64)[:3, 3]
    cam = (np.asarray(points_ego, np.float64) - trans) @ rot  # R^T (p - t), row-wise
    uvw = cam @ np.asarray(intrinsics, np.float64).T
    depth = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    return uv, depth


def ground_points(
    intrinsics: NDArray[Any], sensor_to_ego: NDArray[Any], uv: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Where the rays of pixels ``uv`` (N, 2) meet the ground z = 0 (ego frame): (N, 2) x, y and a hit mask.

    A ray that points up or runs farther than :data:`MAX_DRAW_RANGE_M` misses.
    """
    rot = np.asarray(sensor_to_ego, np.float64)[:3, :3]
    trans = np.asarray(sensor_to_ego, np.float64)[:3, 3]
    pix = np.concatenate([uv, np.ones((len(uv), 1))], axis=1)
    rays = pix @ np.linalg.inv(np.asarray(intrinsics, np.float64)).T @ rot.T  # R K^-1 (u, v, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -trans[2] / rays[:, 2]
    hit = (rays[:, 2] < -1e-9) & (s > 0)
    pts = trans[None, :2] + np.where(hit, s, 0.0)[:, None] * rays[:, :2]
    hit &= np.hypot(pts[:, 0] - trans[0], pts[:, 1] - trans[1]) <= MAX_DRAW_RANGE_M
    return pts, hit


def forward_camera(sensor_to_ego: NDArray[Any]) -> int:
    """Index of the camera (K, 4, 4) whose optical axis points most along the ego's +x."""
    return int(np.argmax(np.asarray(sensor_to_ego)[:, 0, 2]))


def camera_azimuths_deg(sensor_to_ego: NDArray[Any]) -> NDArray[np.float64]:
    """Azimuth (deg, counter-clockwise from the ego's +x) of each camera's optical axis (K,)."""
    axis = np.asarray(sensor_to_ego, np.float64)[:, :3, 2]
    return np.asarray(np.degrees(np.arctan2(axis[:, 1], axis[:, 0])), np.float64)


def sheet_layout(sensor_to_ego: NDArray[Any]) -> list[list[int]]:
    """Two rows of camera indices: those facing forward left to right, then those facing back.

    Any number of cameras (six on nuScenes, seven ring cameras on av2), from their extrinsics.
    """
    az = camera_azimuths_deg(sensor_to_ego)
    front = sorted((i for i in range(len(az)) if abs(az[i]) <= 90.0), key=lambda i: -az[i])
    back = sorted((i for i in range(len(az)) if abs(az[i]) > 90.0), key=lambda i: az[i] % 360.0)
    return [row for row in (front, back) if row]


def calibration_problems(
    intrinsics: NDArray[Any],
    sensor_to_ego: NDArray[Any],
    present: NDArray[np.bool_],
    channels: tuple[str, ...],
    sample: int,
    image_hw: tuple[int, int],
) -> tuple[list[str], list[str]]:
    """(intrinsics problems, extrinsics problems) of one sample's cameras, one line each.

    ``present`` (K,): the slots that hold a camera (``SampleCameras.present``); the others are skipped.
    """
    h, w = image_hw
    bad_k, bad_t = [], []
    for c, ch in enumerate(channels):
        k, t = np.asarray(intrinsics[c], np.float64), np.asarray(sensor_to_ego[c], np.float64)
        if not present[c]:
            continue  # the sample has no camera of this channel
        where = f"{ch} of sample {sample}"
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        if not (fx > 0 and fy > 0):
            bad_k.append(f"{where}: focal lengths ({fx:.1f}, {fy:.1f}) px not positive")
        else:
            fov = math.degrees(2 * math.atan(w / 2 / fx))
            if not FOV_DEG[0] <= fov <= FOV_DEG[1]:
                bad_k.append(
                    f"{where}: horizontal field of view {fov:.0f} deg (fx {fx:.1f} px on a {w} px wide "
                    "input): intrinsics not scaled to the resized image?"
                )
        if not (w / 4 <= cx <= 3 * w / 4 and h / 4 <= cy <= 3 * h / 4):
            bad_k.append(
                f"{where}: principal point ({cx:.1f}, {cy:.1f}) px outside the central half of the "
                f"{w} x {h} input: intrinsics of another image size?"
            )
        rot = t[:3, :3]
        orth = float(np.abs(rot.T @ rot - np.eye(3)).max())
        if orth > 1e-3 or np.linalg.det(rot) < 0 or np.abs(t[3] - [0, 0, 0, 1]).max() > 1e-6:
            bad_t.append(
                f"{where}: sensor_to_ego is not a rigid transform (|R^T R - I| {orth:.3g}, "
                f"det {np.linalg.det(rot):.3f}, last row {t[3].round(3).tolist()})"
            )
        elif not CAMERA_HEIGHT_M[0] <= t[2, 3] <= CAMERA_HEIGHT_M[1]:
            bad_t.append(f"{where}: camera {t[2, 3]:.2f} m above the ground (ego z = 0)")
    return bad_k, bad_t


def ground_ahead(
    gt: NDArray[np.uint8], manifest: StoreManifest, intrinsics: NDArray[Any], sensor_to_ego: NDArray[Any]
) -> tuple[int, int]:
    """(visible, total) GT road points 5-30 m ahead projected into the most forward camera.

    Visible: in front of the camera, inside the model's input and below its horizon (v > cy - the
    principal row, for a camera above the ground). Points: pixel centres of any road-surface GT
    channel within 3 m of the ego's axis.
    """
    tile = manifest.tile
    road = np.asarray(gt[road_channel_indices(manifest)].any(axis=0), dtype=bool)
    centres = tile.pixel_centres_ego()
    x, y = centres[..., 0], centres[..., 1]
    near = road & (x >= AHEAD_X_M[0]) & (x <= AHEAD_X_M[1]) & (np.abs(y) <= 3.0)
    if not near.any():
        return 0, 0
    pts = np.concatenate([centres[near], np.zeros((int(near.sum()), 1))], axis=1)
    c = forward_camera(sensor_to_ego)
    uv, depth = project(pts, intrinsics[c], sensor_to_ego[c])
    h, w = _input_hw()
    cy = float(np.asarray(intrinsics[c])[1, 2])
    ok = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= w) & (uv[:, 1] >= cy) & (uv[:, 1] <= h)
    return int(ok.sum()), len(pts)


def _input_hw() -> tuple[int, int]:
    return CAMERA_INPUT_HW


def camera_checks(
    store: str | Path, manifest: StoreManifest, picks: NDArray[np.int64], also: Sequence[int] = ()
) -> tuple[dict[str, Any] | None, list[Check]]:
    """verify.json ``cameras`` and its checks, on up to :data:`CALIBRATION_SAMPLES` of ``picks`` and ``also``.

    ``also``: samples that are drawn (their images must read too). None and no check for a store
    without cameras. Each sample's images are read as the model reads them; a sample whose images
    do not read fails ``camera images`` (its error names the file) and is left out of the other
    checks (``unreadable_samples``), which run when at least one sample reads (``checked``). A
    store without a camera cache whose dataroot holds none of those images (maps and poses only)
    gets no check and ``checked`` false with the reason (verify prints it as an info line).
    """
    if not manifest.camera_channels:
        return None, []

    ds = StoreDataset(store, cameras=True, decode="scaled")  # a decode of each image, the fast way
    tiles = StoreDataset(store)  # the GT tile of a sample, without reading its cameras again
    chosen = sorted({*(int(i) for i in picks[:CALIBRATION_SAMPLES]), *(int(i) for i in also)})
    if not ds.cached:
        paths = [p for i in chosen for p in ds.camera_paths(i) if p is not None]
        if paths and not any(p.is_file() for p in paths):
            # a dataroot without its images (maps and poses only), as rasterize's note said: the
            # store is for use without cameras; said in verify.json and an info line, not a failure
            reason = (
                f"none of the {len(paths)} camera images of {len(chosen)} samples is under {ds.dataroot} "
                f"(first: {paths[0]}): the store is usable without cameras only; put the images there "
                "to check them"
            )
            return {"checked": False, "reason": reason, "samples": 0, "images_absent": True}, []
    h, w = _input_hw()
    bad_k: list[str] = []
    bad_t: list[str] = []
    unreadable: list[tuple[int, str]] = []
    visible = total = images = 0
    worst: tuple[float, int] | None = None
    for i in chosen:
        try:
            cams = ds.sample_cameras(i)
        except SdprepError as exc:
            unreadable.append((i, str(exc)))
            continue
        images += int(cams.present.sum())
        intr, ext = cams.intrinsics, cams.sensor_to_ego
        k_lines, t_lines = calibration_problems(intr, ext, cams.present, manifest.camera_channels, i, (h, w))
        bad_k += k_lines
        bad_t += t_lines
        seen, n = ground_ahead(tiles[i]["gt"].numpy(), manifest, intr, ext)
        visible, total = visible + seen, total + n
        if n and (worst is None or seen / n < worst[0]):
            worst = (seen / n, i)
    read = len(chosen) - len(unreadable)
    frac = visible / total if total else None
    doc = {
        "checked": read > 0,
        "samples": read,
        "unreadable_samples": [i for i, _ in unreadable],
        "unreadable": [msg for _, msg in unreadable[:20]],
        "channels": list(manifest.camera_channels),
        "input_hw": [h, w],
        "camera_fit": manifest.camera_fit,
        "cache": None if manifest.camera_cache is None else manifest.camera_cache.to_dict(),
        "intrinsics_problems": bad_k[:20],
        "extrinsics_problems": bad_t[:20],
        "ground_ahead_points": total,
        "ground_ahead_visible": frac,
    }
    if unreadable:
        doc["reason"] = unreadable[0][1]
    source = "the store's camera cache" if ds.cached else f"the JPEGs under {ds.dataroot}"
    checks = [
        Check(
            "camera images",
            not unreadable,
            f"{len(unreadable)} of {len(chosen)} samples do not read, first: {unreadable[0][1]}"
            if unreadable
            else f"{images} images of {len(chosen)} samples read",
            f"every camera image of the checked samples reads from {source}",
        )
    ]
    if not read:
        return doc, checks
    checks += [
        Check(
            "camera intrinsics",
            not bad_k,
            f"{len(bad_k)} problems" + (f", first: {bad_k[0]}" if bad_k else f" in {read} samples"),
            f"fx, fy > 0, field of view {FOV_DEG[0]:.0f}-{FOV_DEG[1]:.0f} deg, principal point in the "
            f"central half of the {w} x {h} input",
        ),
        Check(
            "camera extrinsics",
            not bad_t,
            f"{len(bad_t)} problems" + (f", first: {bad_t[0]}" if bad_t else f" in {read} samples"),
            f"sensor_to_ego rigid (|R^T R - I| <= 1e-3, det +1), camera "
            f"{CAMERA_HEIGHT_M[0]}-{CAMERA_HEIGHT_M[1]} m above the ground",
        ),
    ]
    if frac is not None:
        where = "" if worst is None or frac >= MIN_AHEAD_VISIBLE else f" (worst: sample {worst[1]})"
        checks.append(
            Check(
                "camera ground ahead",
                frac >= MIN_AHEAD_VISIBLE,
                f"{frac:.0%} of {total} GT road points {AHEAD_X_M[0]:.0f}-{AHEAD_X_M[1]:.0f} m ahead "
                f"in the forward camera's image, below its horizon{where}",
                f">= {MIN_AHEAD_VISIBLE:.0%} (else sensor_to_ego or the intrinsics are wrong)",
            )
        )
    return doc, checks


def overlay_layers(gt: NDArray[np.uint8], sd_road: NDArray[np.bool_], names: tuple[str, ...]) -> list[Layer]:
    """(name, tile mask (H, W), colour, opacity, filled) of what is drawn into the cameras, in paint order."""
    layers: list[Layer] = [("SD road (OSM)", sd_road, *SD_OVERLAY)]
    layers += [(n, gt[names.index(n)] > 0, col, a, f) for n, col, a, f in OVERLAY if n in names]
    return layers


def draw_camera(
    image_rgb: NDArray[np.uint8],
    intrinsics: NDArray[Any],
    sensor_to_ego: NDArray[Any],
    layers: list[Layer],
    manifest: StoreManifest,
    aspect: float | None = None,
) -> NDArray[np.float64]:
    """One camera's model input (H, W, 3), :data:`DISPLAY_SCALE` x W wide, the ground layers tinted in.

    ``aspect`` (source h / w) restores the source image's proportions for display (the model's
    input squeezes it); the projection stays the model's. Each display pixel's ray meets the
    ground (z = 0) at an ego point; the tile pixel there gives the layers it is painted with. So a
    wrong calibration moves the road paint off the road.
    """
    import cv2

    h, w = image_rgb.shape[:2]
    wd = w * DISPLAY_SCALE
    hd = round(wd * aspect) if aspect else h * DISPLAY_SCALE
    big = cv2.resize(image_rgb, (wd, hd), interpolation=cv2.INTER_LINEAR)
    out = big.astype(np.float64) / 255.0
    rows, cols = np.mgrid[0:hd, 0:wd]
    uv = np.stack([(cols.ravel() + 0.5) * w / wd, (rows.ravel() + 0.5) * h / hd], axis=1)
    pts, hit = ground_points(intrinsics, sensor_to_ego, uv)
    tile = manifest.tile
    px = np.floor(tile.ego_to_pixel(pts)).astype(np.int64)
    inside = (
        hit & (px[:, 0] >= 0) & (px[:, 0] < tile.width_px) & (px[:, 1] >= 0) & (px[:, 1] < tile.height_px)
    )
    flat = out.reshape(-1, 3)
    idx = np.flatnonzero(inside)
    col, row = px[idx, 0], px[idx, 1]
    for _, mask, colour, alpha, filled in layers:
        on_img = np.zeros(hd * wd, bool)
        on_img[idx[mask[row, col]]] = True
        if filled:
            flat[on_img] = (1 - alpha) * flat[on_img] + alpha * np.asarray(colour)
        # the outline: where the layer's label changes between neighbouring pixels
        grid = on_img.reshape(hd, wd)
        edge = np.zeros_like(grid)
        edge[:, 1:] |= grid[:, 1:] != grid[:, :-1]
        edge[1:, :] |= grid[1:, :] != grid[:-1, :]
        line = cv2.dilate(edge.astype(np.uint8), np.ones((2, 2), np.uint8)).astype(bool).ravel()
        a = 1.0 if filled else alpha
        flat[line] = (1 - a) * flat[line] + a * np.asarray(colour)
    return out


def camera_sheet(store: str | Path, manifest: StoreManifest, i: int, path: Path) -> Path:
    """``path``: sample ``i``'s cameras (the Dataset's item) with GT and SD on the ground, a legend."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    ds = StoreDataset(store, cameras=True)
    item = ds[i]  # the store's own indices (none given)
    images = item["images"].numpy().transpose(0, 2, 3, 1) * IMAGE_STD + IMAGE_MEAN
    rgb = np.clip(np.rint(images * 255.0), 0, 255).astype(np.uint8)
    intr, ext = item["intrinsics"].numpy(), item["sensor_to_ego"].numpy()
    gt = item["gt"].numpy()
    sd = item["sd"].numpy()  # cut to the GT tile (no noise: the margin dropped)
    sd_idx = manifest.sd_channel_index("road")
    sd_road = np.asarray(sd[sd_idx] > 0 if sd_idx is not None else sd.any(axis=0), dtype=bool)
    layers = overlay_layers(gt, sd_road, manifest.gt_channels)
    grid = sheet_layout(ext)
    n_cols = max(len(r) for r in grid)
    h, w = rgb.shape[1:3]
    cams = ds.sample_cameras(i, images=False)
    aspects = cams.shown_aspects
    tallest = max((a for a in aspects if a), default=h / w)
    fig, axes = plt.subplots(
        len(grid), n_cols, figsize=(4.6 * n_cols, (4.6 * tallest + 0.6) * len(grid) + 1.4), squeeze=False
    )
    for ax in axes.ravel():
        ax.axis("off")
    for r, row in enumerate(grid):
        for c, cam in enumerate(row):
            if not cams.present[cam]:
                continue
            ax = axes[r][c]
            ax.imshow(draw_camera(rgb[cam], intr[cam], ext[cam], layers, manifest, aspects[cam]))
            ax.set_title(
                f"{manifest.camera_channels[cam]} ({camera_azimuths_deg(ext)[cam]:+.0f} deg)", fontsize=9
            )
    root = open_store(store).root
    token, city = str(root["sample_token"][i]), str(root["city"][i])
    x, y, yaw = (float(v) for v in root["pose"][i])
    fig.suptitle(
        f"sample {i}: {token}  |  {city}  |  pose ({x:.1f}, {y:.1f}) m, {math.degrees(yaw):.1f} deg\n"
        f"GT tiles and SD road on the ground (ego z = 0) through the Dataset's images, intrinsics and "
        f"sensor_to_ego\n({h} x {w} model input, camera fit {manifest.camera_fit}, shown in the "
        "source's proportions)",
        fontsize=10,
    )
    handles = [
        Patch(
            facecolor=(*col, alpha) if filled else "none",
            edgecolor=col,
            lw=2,
            label=name.replace("_", " ") + ("" if mask.any() else " (none in this tile)"),
        )
        for name, mask, col, alpha, filled in layers
    ]
    legend = fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=9, frameon=True)
    legend.get_frame().set_facecolor("0.45")
    fig.tight_layout(rect=(0, 0.05, 1, 0.9))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def camera_sheets(store: str | Path, manifest: StoreManifest, picks: list[int], folder: Path) -> list[Path]:
    """``folder/cameras_<i>.png`` for each sample of ``picks``.

    Give it samples whose images read: :func:`camera_checks` is given them and fails ``camera
    images`` for the others.
    """
    return [camera_sheet(store, manifest, i, folder / f"cameras_{i:06d}.png") for i in picks]
