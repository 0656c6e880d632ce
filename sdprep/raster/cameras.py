"""The model's camera input: one resize per camera image, shared by the store's camera cache and the Dataset.

BLOS-BEV (after LSS) takes each camera at :data:`CAMERA_INPUT_HW`. The reference resize is a full
decode of the JPEG and ``cv2.INTER_AREA`` down to that size; ``sdprep rasterize`` writes it into the
store once (``cam_image``, docs/rasterize.md), the Dataset decodes and resizes the same way when a
store has no cache (docs/model.md). Torch-free, so the rasterize workers import it.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import BinaryIO, Final

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.errors import InputFileError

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
#: JPEG decode modes and the libjpeg(-turbo) scaled decode each asks for: ``full`` (the reference),
#: ``reduced_N`` (decode at 1/N of the size, where that still covers the input; else in full), and
#: ``scaled``: the smallest of those whose decode still covers twice the input in both axes, so the
#: final INTER_AREA still averages at least 2 x 2 decoded pixels (docs/model.md measures each).
DECODE_FLAGS: Final[dict[str, int]] = {
    "full": cv2.IMREAD_COLOR,
    "reduced_2": cv2.IMREAD_REDUCED_COLOR_2,
    "reduced_4": cv2.IMREAD_REDUCED_COLOR_4,
    "reduced_8": cv2.IMREAD_REDUCED_COLOR_8,
    "scaled": cv2.IMREAD_COLOR,  # resolved per image by its size (:func:`decode_factor`)
}
_REDUCED: Final[dict[int, int]] = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}
#: How the camera cache stores each resized image: ``zstd`` (raw BGR pixels, lossless Blosc zstd 5,
#: array ``cam_image``) or ``jpeg95`` (a JPEG of quality 95 per image, array ``cam_jpeg``).
CAMERA_STORAGES: Final[tuple[str, ...]] = ("zstd", "jpeg95")
#: The quality of ``jpeg95``.
CAMERA_JPEG_QUALITY: Final[int] = 95


def decode_factor(src_hw: tuple[int, int], decode: str) -> int:
    """The libjpeg scale denominator (1, 2, 4 or 8) ``decode`` uses for a source of ``src_hw`` (h, w)."""
    h, w = CAMERA_INPUT_HW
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


def read_camera(path: Path, decode: str = "full") -> tuple[NDArray[np.uint8], tuple[int, int]]:
    """The image at ``path`` resized to :data:`CAMERA_INPUT_HW`, BGR uint8 (H, W, 3), and its source (h, w).

    ``decode`` ``full`` is the reference; the others decode at a reduced size first
    (:data:`DECODE_FLAGS`, :func:`decode_factor`) and ``scaled`` also resizes in two cheap steps
    (:func:`resize_for_model`): faster, within the tolerance of docs/model.md. The source size is
    that of the full image in every mode (it scales the intrinsics). A missing or undecodable file
    is an :class:`InputFileError` naming it.
    """
    # checked first: cv2 prints a warning line of its own for a missing file (a stat: a few us)
    if not path.is_file():
        raise InputFileError(f"camera image {path} not found: restore the file")
    if decode not in DECODE_FLAGS:
        raise ValueError(f"decode {decode!r} is unknown; use one of {', '.join(DECODE_FLAGS)}")
    data = np.fromfile(path, np.uint8)  # read once: the header's size and the decode share it
    src_hw = None
    flag = cv2.IMREAD_COLOR
    if decode != "full":
        src_hw = _header_size(data, path)
        flag = _REDUCED[decode_factor(src_hw, decode)]
    img = cv2.imdecode(data, flag) if data.size else None
    if img is None:
        raise InputFileError(
            f"camera image {path} cannot be decoded (damaged or not an image): restore the file"
        )
    if src_hw is None:
        src_hw = (int(img.shape[0]), int(img.shape[1]))
    return resize_for_model(np.asarray(img, dtype=np.uint8), two_step=decode == "scaled"), src_hw


def resize_for_model(img: NDArray[np.uint8], two_step: bool = False) -> NDArray[np.uint8]:
    """A decoded BGR image resized to :data:`CAMERA_INPUT_HW`: ``cv2.INTER_AREA`` (the reference).

    ``two_step`` (the ``scaled`` decode, :data:`SCALED_INTERPOLATION`): per axis an integer
    m = 2 where the image is 2 to 4 times the input (4 and more: m = its integer ratio), so that
    ``cv2.INTER_LINEAR`` to m times the input shrinks by less than 2 (every pixel still counts),
    then ``INTER_AREA`` by the integer m x m, which OpenCV does without fractional weights (for 2 x 2
    with SIMD). On 1/2-decoded nuScenes images that is about a third of the fractional
    ``INTER_AREA``'s time (~3 ms against ~10 a sample) for 0.1 grey level more difference
    (docs/model.md). An image under twice the input in either axis takes ``INTER_AREA`` alone.
    """
    h, w = CAMERA_INPUT_HW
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


def resized_intrinsics(intrinsics: NDArray[np.float32], src_hw: NDArray[np.integer]) -> NDArray[np.float32]:
    """Intrinsics (K, 3, 3) of images of size ``src_hw`` (K, 2) for their :data:`CAMERA_INPUT_HW` resize.

    Rows 0 and 1 scale by W / w and H / h; a camera with source size 0 (absent) keeps its matrix.
    """
    out = intrinsics.copy()
    h, w = CAMERA_INPUT_HW
    for c, (sh, sw) in enumerate(np.asarray(src_hw).tolist()):
        if sh > 0 and sw > 0:
            out[c, 0] *= w / sw
            out[c, 1] *= h / sh
    return out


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
    "CAMERA_STORAGES",
    "DECODE_FLAGS",
    "SCALED_INTERPOLATION",
    "decode_factor",
    "decode_jpeg",
    "encode_jpeg",
    "image_size",
    "normalised_lut",
    "read_camera",
    "resize_for_model",
    "resized_intrinsics",
]
