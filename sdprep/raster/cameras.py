"""The model's camera input: one resize per camera image, shared by the store's camera cache and the Dataset.

BLOS-BEV (after LSS) takes each camera at :data:`CAMERA_INPUT_HW`. The reference resize is a full
decode of the JPEG and ``cv2.INTER_AREA`` down to that size; ``sdprep rasterize`` writes it into the
store once (``cam_image``, docs/rasterize.md), the Dataset decodes and resizes the same way when a
store has no cache (docs/model.md). Torch-free, so the rasterize workers import it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Final

import cv2
import numpy as np
from numpy.typing import NDArray

from sdprep.errors import InputFileError

#: (H, W) of each camera image the model sees: LSS's input size (Philion & Fidler 2020, section 5),
#: kept by BLOS-BEV (six 128 x 352 images).
CAMERA_INPUT_HW: Final[tuple[int, int]] = (128, 352)
#: The interpolation of the reference resize (recorded in the manifest's ``camera_cache``).
CAMERA_INTERPOLATION: Final[str] = "INTER_AREA"
#: JPEG decode modes: ``full`` (the reference) or libjpeg's scaled decode to half size.
DECODE_FLAGS: Final[dict[str, int]] = {"full": cv2.IMREAD_COLOR, "reduced_2": cv2.IMREAD_REDUCED_COLOR_2}


def read_camera(path: Path, decode: str = "full") -> tuple[NDArray[np.uint8], tuple[int, int]]:
    """The image at ``path`` resized to :data:`CAMERA_INPUT_HW`, BGR uint8 (H, W, 3), and its source (h, w).

    ``decode`` ``full`` is the reference; ``reduced_2`` decodes at half size first (faster, within
    the tolerance of docs/model.md) where half size still covers the input (else it decodes in full).
    The source size is that of the full image in either mode (it scales the intrinsics). A missing
    or undecodable file is an :class:`InputFileError` naming it.
    """
    # checked first: cv2 prints a warning line of its own for a missing file (a stat: a few us)
    if not path.is_file():
        raise InputFileError(f"camera image {path} not found: restore the file")
    flag = DECODE_FLAGS[decode]
    src_hw = None
    if decode == "reduced_2":
        src_hw = _jpeg_size(path)
        if src_hw[0] < 2 * CAMERA_INPUT_HW[0] or src_hw[1] < 2 * CAMERA_INPUT_HW[1]:
            flag = DECODE_FLAGS["full"]  # half size would be smaller than the input: no gain, a blur
    img = cv2.imread(str(path), flag)
    if img is None:
        raise InputFileError(
            f"camera image {path} cannot be decoded (damaged or not an image): restore the file"
        )
    if src_hw is None:
        src_hw = (int(img.shape[0]), int(img.shape[1]))
    h, w = CAMERA_INPUT_HW
    out = np.asarray(cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA), dtype=np.uint8)
    return out, src_hw


def _jpeg_size(path: Path) -> tuple[int, int]:
    """(h, w) of the image file at ``path`` from its header (no decode)."""
    from PIL import Image

    with Image.open(path) as im:
        return int(im.size[1]), int(im.size[0])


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
    "DECODE_FLAGS",
    "normalised_lut",
    "read_camera",
    "resized_intrinsics",
]
