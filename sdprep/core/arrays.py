"""The names of a store's arrays (docs/contract.md section 6): one constant per array, not a literal per use.

Tiles and flags are written a shard at a time; the per-sample tables in chunks of many shards.
"""

from __future__ import annotations

from typing import Final

#: SD tiles, (N, C_sd, H + 2 m, W + 2 m) uint8 0/1, m = the manifest's ``sd_margin_px``.
SD: Final = "sd"
#: GT tiles, (N, C_gt, H, W) uint8 0/1, in the manifest's ``gt_channels`` order.
GT: Final = "gt"
#: Ego pose per sample, (N, 3) float64: x_m, y_m, yaw_rad in the map frame.
POSE: Final = "pose"
#: The dataset's sample token, (N,) str.
SAMPLE_TOKEN: Final = "sample_token"
#: The sample's city (map) name, (N,) str.
CITY: Final = "city"
#: The sample's timestamp, (N,) int64, microseconds.
TIMESTAMP_US: Final = "timestamp_us"
#: Whether the sample's GT tile is empty (no HD map under it), (N,) bool.
EMPTY_GT: Final = "empty_gt"
#: Whether the sample's shard is written, (N,) bool: ``--resume`` renders the rest.
DONE: Final = "done"
#: Camera image paths relative to the dataroot, (N, K) str ("" where the sample lacks the channel).
CAM_PATH: Final = "cam_path"
#: Camera intrinsics, (N, K, 3, 3) float64, of the image at its source size.
CAM_INTRINSICS: Final = "cam_intrinsics"
#: Camera sensor-to-ego transforms, (N, K, 4, 4) float64.
CAM_SENSOR_TO_EGO: Final = "cam_sensor_to_ego"
#: The camera cache: each image resized for the model, (N, K, H_in, W_in, 3) uint8 BGR.
CAM_IMAGE: Final = "cam_image"
#: The cached images' source sizes, (N, K, 2) int32 (h, w); 0 where absent.
CAM_IMAGE_SRC_HW: Final = "cam_image_src_hw"
