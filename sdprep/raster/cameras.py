"""The model's camera input: one resize per camera image, shared by the store's camera cache and the Dataset.

BLOS-BEV (after LSS) takes each camera at :data:`CAMERA_INPUT_HW`. The reference resize is a full
decode of the JPEG and ``cv2.INTER_AREA`` down to that size; ``sdprep rasterize`` writes it into the
store once (``cam_image``, docs/rasterize.md), the Dataset decodes and resizes the same way when a
store has no cache (docs/model.md). The store's ``camera_fit`` says how the image becomes the input
(:func:`fit_geometry`: squashed, or LSS's aspect-keeping resize and crop) and
:func:`resized_intrinsics` follows it; :func:`cameras_present` is the one rule for a camera slot
without an image. Torch-free, so the rasterize workers import it.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, BinaryIO, Final, NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.errors import InputFileError
from sdprep.raster.config import check_camera_choice

#: (H, W) of each camera image the model sees: LSS's input size (Philion & Fidler 2020, section 5),
#: kept by BLOS-BEV (six 128 x 352 images).
CAMERA_INPUT_HW: Final[tuple[int, int]] = (128, 352)
#: The interpolation of the reference resize (recorded in the manifest's ``camera_cache``).
CAMERA_INTERPOLATION: Final[str] = "INTER_AREA"
#: The resize of the ``scaled`` decode (the manifest's ``camera_cache.interpolation`` for it):
#: ``cv2.INTER_LINEAR`` to an integer multiple of the input (twice it where the decode is under four
#: times the input in that axis), then ``cv2.INTER_AREA`` by that integer factor; a decode under
#: twice the input in an axis takes ``INTER_AREA`` alone (:func:`resize_for_model`, docs/model.md).
SCALED_INTERPOLATION: Final[str] = "INTER_LINEAR+INTER_AREA"
#: The libjpeg(-turbo) scaled decode of each scale denominator (``decode`` ``full``: 1,
#: ``reduced_N``: N where that still covers the resize, ``scaled``: :func:`decode_factor`); the
#: decode names are :data:`sdprep.raster.config.CAMERA_DECODES`.
_REDUCED: Final[dict[int, int]] = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}
#: LSS's evaluation crop (Philion & Fidler 2020, ``data_aug_conf['bot_pct_lim']`` of their
#: ``train.py``): the fraction of the resized image's height kept below the crop, drawn in
#: (0.0, 0.22) at train time and its mean at evaluation.
LSS_BOT_PCT_LIM: Final[tuple[float, float]] = (0.0, 0.22)
#: The quality of ``jpeg95``.
CAMERA_JPEG_QUALITY: Final[int] = 95


def cameras_present(paths: NDArray[Any]) -> NDArray[np.bool_]:
    """Which camera slots of ``cam_path`` entries ``paths`` (any shape) hold an image: the non-empty ones.

    The one rule for "this sample has no camera of this channel" (the store writes ``""`` there,
    zero intrinsics and sensor_to_ego, and a zero source size in the camera cache): the rasterize
    worker, the Dataset and ``sdprep verify`` all ask it here.
    """
    return np.asarray(np.asarray(paths) != "", dtype=bool)


class FitGeometry(NamedTuple):
    """How one source image becomes the model's input: resized to ``resized_hw``, then cropped.

    The crop keeps rows ``top .. top + H`` and columns ``left .. left + W`` of the resized image
    (H, W = :data:`CAMERA_INPUT_HW`); ``squash`` resizes straight to the input (no crop).
    """

    resized_hw: tuple[int, int]
    top: int
    left: int


def fit_geometry(src_hw: tuple[int, int], fit: str) -> FitGeometry:
    """The resize and crop of a source of ``src_hw`` (h, w) under ``fit`` (docs/model.md).

    ``squash``: straight to :data:`CAMERA_INPUT_HW` (1600 x 900 -> 352 x 128: x 0.22, y 0.142).
    ``lss``: LSS's evaluation fit (``sample_augmentation`` of their ``data.py``, ``train=False``):
    scale by max(H / h, W / w) keeping the aspect ratio (x 0.22: 352 x 198), crop the columns
    around the centre and the rows ``int((1 - mean(LSS_BOT_PCT_LIM)) * newH) - H`` from the top
    (48 rows off the top, 22 off the bottom), clamped to the resized image.
    """
    check_camera_choice("camera_fit", fit)
    h, w = CAMERA_INPUT_HW
    if fit == "squash":
        return FitGeometry((h, w), 0, 0)
    scale = max(h / src_hw[0], w / src_hw[1])
    new_h, new_w = int(src_hw[0] * scale), int(src_hw[1] * scale)
    new_h, new_w = max(new_h, h), max(new_w, w)  # int() may round a side just under the input
    top = int((1 - sum(LSS_BOT_PCT_LIM) / 2) * new_h) - h
    return FitGeometry((new_h, new_w), min(max(top, 0), new_h - h), (new_w - w) // 2)


def decode_factor(src_hw: tuple[int, int], decode: str, fit: str = "squash") -> int:
    """The libjpeg scale denominator (1, 2, 4 or 8) ``decode`` uses for a source of ``src_hw`` (h, w).

    A reduced decode must still cover the resize of ``fit`` (:func:`fit_geometry`), ``scaled``
    twice it.
    """
    check_camera_choice("camera_decode", decode)
    h, w = fit_geometry(src_hw, fit).resized_hw
    if decode == "full":
        return 1
    factors: tuple[int, ...]
    if decode == "scaled":
        cover = 2  # the decode keeps twice the input: INTER_AREA then averages >= 2 x 2 pixels
        factors = (8, 4, 2)
    else:
        cover, factors = 1, (int(decode.rsplit("_", 1)[1]),)
    for f in factors:
        if src_hw[0] >= cover * f * h and src_hw[1] >= cover * f * w:
            return f
    return 1  # a reduced image would be smaller than the input: no gain, a blur


def read_camera(
    path: Path, decode: str = "full", fit: str = "squash"
) -> tuple[NDArray[np.uint8], tuple[int, int]]:
    """The image at ``path`` fitted to :data:`CAMERA_INPUT_HW`, BGR uint8 (H, W, 3), and its source (h, w).

    ``decode`` ``full`` is the reference; the others decode at a reduced size first
    (:func:`decode_factor`) and ``scaled`` also resizes in two cheap steps
    (:func:`resize_for_model`): faster, within the tolerance of docs/model.md. ``fit``: the store's
    ``camera_fit`` (:func:`fit_geometry`). The source size is that of the full image in every mode
    (it scales the intrinsics). A missing or undecodable file is an :class:`InputFileError` naming it.
    """
    # checked first: cv2 prints a warning line of its own for a missing file (a stat: a few us)
    if not path.is_file():
        raise InputFileError(f"camera image {path} not found: restore the file")
    check_camera_choice("camera_decode", decode)
    data = np.fromfile(path, np.uint8)  # read once: the header's size and the decode share it
    src_hw = None
    flag = cv2.IMREAD_COLOR
    if decode != "full" or fit != "squash":
        src_hw = _header_size(data, path)
        flag = _REDUCED[decode_factor(src_hw, decode, fit)]
    img = cv2.imdecode(data, flag) if data.size else None
    if img is None:
        raise InputFileError(
            f"camera image {path} cannot be decoded (damaged or not an image): restore the file"
        )
    if src_hw is None:
        src_hw = (int(img.shape[0]), int(img.shape[1]))
    geo = fit_geometry(src_hw, fit)
    resized = resize_for_model(np.asarray(img, dtype=np.uint8), decode == "scaled", geo.resized_hw)
    h, w = CAMERA_INPUT_HW
    return np.ascontiguousarray(resized[geo.top : geo.top + h, geo.left : geo.left + w]), src_hw


def resize_for_model(
    img: NDArray[np.uint8], two_step: bool = False, out_hw: tuple[int, int] = CAMERA_INPUT_HW
) -> NDArray[np.uint8]:
    """A decoded BGR image resized to ``out_hw`` (the input, or the ``lss`` fit's resize): ``cv2.INTER_AREA``.

    ``two_step`` (the ``scaled`` decode, :data:`SCALED_INTERPOLATION`): per axis an integer
    m = 2 where the image is 2 to 4 times the output (4 and more: m = its integer ratio), so that
    ``cv2.INTER_LINEAR`` to m times the output shrinks by less than 2 (every pixel still counts),
    then ``INTER_AREA`` by the integer m x m, which OpenCV does without fractional weights (for 2 x 2
    with SIMD). On 1/2-decoded nuScenes images that is about a third of the fractional
    ``INTER_AREA``'s time (~3 ms against ~10 a sample) for 0.1 grey level more difference
    (docs/model.md). An image under twice the output in either axis takes ``INTER_AREA`` alone.
    """
    h, w = out_hw
    src_h, src_w = int(img.shape[0]), int(img.shape[1])
    if two_step and src_h >= 2 * h and src_w >= 2 * w:
        my = 2 if src_h < 4 * h else src_h // h
        mx = 2 if src_w < 4 * w else src_w // w
        if (src_h, src_w) != (my * h, mx * w):
            img = np.asarray(cv2.resize(img, (mx * w, my * h), interpolation=cv2.INTER_LINEAR), np.uint8)
    return np.asarray(cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA), dtype=np.uint8)


def encode_jpeg(image: NDArray[np.uint8]) -> bytes:
    """One resized BGR image (H, W, 3) as the JPEG of the ``jpeg95`` camera storage."""
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, CAMERA_JPEG_QUALITY])
    if not ok:
        raise ValueError("encode_jpeg: OpenCV could not encode the image")
    return bytes(buf)


def decode_jpeg(data: bytes, where: str) -> NDArray[np.uint8]:
    """A ``jpeg95`` camera image back to BGR (H, W, 3); ``where`` names it in the error of a damaged one."""
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None
    if img is None or img.shape[:2] != CAMERA_INPUT_HW:
        raise InputFileError(f"{where} is damaged (not a {CAMERA_INPUT_HW} JPEG): rasterize the store again")
    return np.asarray(img, dtype=np.uint8)


def image_size(source: Path | BinaryIO) -> tuple[int, int]:
    """(h, w) of the image file at ``source`` (a path or an open binary file) from its header (no decode)."""
    from PIL import Image

    with Image.open(source) as im:
        return int(im.size[1]), int(im.size[0])


def _header_size(data: NDArray[np.uint8], path: Path) -> tuple[int, int]:
    """(h, w) of the image in ``data`` (the bytes of ``path``) from its header; undecodable: an error."""
    from PIL import UnidentifiedImageError

    try:
        return image_size(io.BytesIO(data.tobytes()))
    except (UnidentifiedImageError, OSError) as exc:
        raise InputFileError(
            f"camera image {path} cannot be decoded (damaged or not an image): restore the file"
        ) from exc


def resized_intrinsics(
    intrinsics: NDArray[np.float32], src_hw: NDArray[np.integer], fit: str = "squash"
) -> NDArray[np.float32]:
    """Intrinsics (K, 3, 3) of images of size ``src_hw`` (K, 2) for their :data:`CAMERA_INPUT_HW` input.

    Rows 0 and 1 scale by the resize of ``fit`` (newW / w, newH / h, :func:`fit_geometry`), then the
    principal point moves by the crop (cx - left, cy - top). Pixel centres at i + 0.5 on both
    sides, as cv2's resize maps them. A camera with source size 0 (absent) keeps its matrix.
    """
    out = intrinsics.copy()
    for c, (sh, sw) in enumerate(np.asarray(src_hw).tolist()):
        if sh > 0 and sw > 0:
            geo = fit_geometry((sh, sw), fit)
            out[c, 0] *= geo.resized_hw[1] / sw
            out[c, 1] *= geo.resized_hw[0] / sh
            out[c, 0, 2] -= geo.left
            out[c, 1, 2] -= geo.top
    return out


def shown_aspect(src_hw: tuple[int, int], fit: str) -> float | None:
    """Height / width, in the source's proportions, of the part of a source image the input shows.

    ``squash``: the source's own h / w (the input squeezes it); ``lss``: about H / W (its crop keeps
    the proportions). None for an absent camera (size 0).
    """
    if not (src_hw[0] > 0 and src_hw[1] > 0):
        return None
    h, w = CAMERA_INPUT_HW
    new_h, new_w = fit_geometry(src_hw, fit).resized_hw
    return (h * src_hw[0] / new_h) / (w * src_hw[1] / new_w)


def normalised_lut(mean: NDArray[np.float32], std: NDArray[np.float32]) -> NDArray[np.float32]:
    """(256, 3) float32: RGB channel c of grey level v as ``(v / 255 - mean[c]) / std[c]``.

    Built with the very float32 operations of a per-pixel normalisation, so a table lookup gives the
    same bits.
    """
    levels = np.arange(256, dtype=np.float32)[:, None].repeat(3, axis=1) / 255.0
    lut: NDArray[np.float32] = ((levels - mean) / std).astype(np.float32)
    return lut


__all__ = [
    "CAMERA_INPUT_HW",
    "CAMERA_INTERPOLATION",
    "CAMERA_JPEG_QUALITY",
    "LSS_BOT_PCT_LIM",
    "SCALED_INTERPOLATION",
    "FitGeometry",
    "cameras_present",
    "decode_factor",
    "decode_jpeg",
    "encode_jpeg",
    "fit_geometry",
    "image_size",
    "normalised_lut",
    "read_camera",
    "resize_for_model",
    "resized_intrinsics",
    "shown_aspect",
]
