"""The six-camera rig of a nuScenes car and a renderer of the ground-plane HD map into its images.

Each image shows what is true of the world: road surface, lane dividers (dashed white) and road
dividers (double yellow), projected through the camera's calibration onto the ground plane z = 0
and fading into haze beyond about 50 m, so that a camera branch has something real to learn.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import shapely
import shapely.ops
from numpy.typing import NDArray
from shapely.geometry import LineString, box

from sdprep.frames.poses import Se3, rotation_from_quaternion
from sdprep.synthetic.hdmap import HdGeometry

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

# nuScenes camera layout (channel, yaw in degrees, position in the ego frame, metres): approximate
# values of the v1.0 calibrated_sensor table (CAM_FRONT at x=1.70, z=1.51; side cameras at +-55 deg).
CAMERA_RIG: tuple[tuple[str, float, tuple[float, float, float]], ...] = (
    ("CAM_FRONT", 0.0, (1.70, 0.02, 1.51)),
    ("CAM_FRONT_RIGHT", -55.0, (1.55, -0.49, 1.50)),
    ("CAM_BACK_RIGHT", -110.0, (1.03, -0.48, 1.56)),
    ("CAM_BACK", 180.0, (0.03, 0.01, 1.58)),
    ("CAM_BACK_LEFT", 110.0, (1.05, 0.48, 1.56)),
    ("CAM_FRONT_LEFT", 55.0, (1.52, 0.49, 1.51)),
)
# Intrinsics of a 1600 x 900 nuScenes camera (CAM_FRONT, v1.0-mini); images here are scaled down.
NUSCENES_FOCAL_PX, NUSCENES_SIZE = 1266.4, (1600, 900)

# Camera optical frame (x right, y down, z forward) -> ego frame (x forward, y left, z up).
_EGO_R_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

SKY = np.array([235, 206, 170], dtype=np.float64)  # BGR, a pale blue
HAZE = np.array([200, 200, 196], dtype=np.float64)
GROUND = (92, 122, 110)  # verge / pavement
ROAD = (78, 78, 78)
WHITE = (235, 235, 235)
YELLOW = (40, 200, 230)


@dataclass(frozen=True)
class Camera:
    """One camera: channel, ``ego_T_cam`` (optical frame), intrinsics (3, 3) and image size (w, h)."""

    channel: str
    ego_T_cam: Se3
    intrinsics: F64
    size: tuple[int, int]


def camera_rig(width_px: int = 400) -> list[Camera]:
    """The six nuScenes cameras at ``width_px`` x (9/16 ``width_px``), intrinsics scaled accordingly."""
    s = width_px / NUSCENES_SIZE[0]
    height_px = round(NUSCENES_SIZE[1] * s)
    k = np.array(
        [
            [NUSCENES_FOCAL_PX * s, 0.0, width_px / 2.0],
            [0.0, NUSCENES_FOCAL_PX * s, height_px / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )
    rig = []
    for channel, yaw_deg, xyz in CAMERA_RIG:
        yaw = np.radians(yaw_deg)
        rz = rotation_from_quaternion([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        rig.append(Camera(channel, Se3(rz @ _EGO_R_OPTICAL, np.array(xyz)), k, (width_px, height_px)))
    return rig


class GroundRenderer:
    """Renders the HD map's ground plane into camera images around one ego pose at a time."""

    def __init__(self, geom: HdGeometry, texture_res_m: float = 0.1, view_m: float = 90.0) -> None:
        self._res = texture_res_m
        self._view = view_m
        self._surface = geom.drivable
        self._surface_tree = shapely.STRtree(geom.drivable)
        self._lane_div = geom.lane_dividers
        self._lane_tree = shapely.STRtree(geom.lane_dividers) if geom.lane_dividers else None
        self._road_div = geom.road_dividers
        self._road_tree = shapely.STRtree(geom.road_dividers) if geom.road_dividers else None

    def _texture(self, centre_xy: F64) -> tuple[U8, F64]:
        """Top-down BGR texture of the square of side 2*view around ``centre_xy`` and its origin."""
        n = int(2 * self._view / self._res)
        origin = centre_xy - self._view
        tex = np.empty((n, n, 3), np.uint8)
        tex[:] = GROUND
        window = box(origin[0], origin[1], origin[0] + 2 * self._view, origin[1] + 2 * self._view)

        def px(coords: F64) -> NDArray[np.int32]:
            return np.round((np.asarray(coords)[:, :2] - origin) / self._res * 8).astype(np.int32)

        for i in self._surface_tree.query(window, predicate="intersects"):
            poly = self._surface[int(i)]
            cv2.fillPoly(tex, [px(poly.exterior.coords)], ROAD, lineType=cv2.LINE_AA, shift=3)
            for ring in poly.interiors:
                cv2.fillPoly(tex, [px(ring.coords)], GROUND, lineType=cv2.LINE_AA, shift=3)
        thick = max(1, round(0.15 / self._res))
        if self._lane_tree is not None:
            for i in self._lane_tree.query(window, predicate="intersects"):
                for dash in _dashes(self._lane_div[int(i)], 3.0, 6.0):
                    cv2.polylines(tex, [px(dash.coords)], False, WHITE, thick, cv2.LINE_AA, shift=3)
        if self._road_tree is not None:
            for i in self._road_tree.query(window, predicate="intersects"):
                line = self._road_div[int(i)]
                for off in (-0.12, 0.12):
                    side = line.offset_curve(off)
                    if not side.is_empty:
                        for part in getattr(side, "geoms", [side]):
                            cv2.polylines(tex, [px(part.coords)], False, YELLOW, thick, cv2.LINE_AA, shift=3)
        return tex, origin

    def render(self, map_T_ego: Se3, cameras: list[Camera], rng: np.random.Generator) -> list[U8]:
        """One BGR image per camera for the ego pose ``map_T_ego`` (ground at z = 0 of the ego frame)."""
        tex, origin = self._texture(map_T_ego.translation[:2])
        images = []
        for cam in cameras:
            w, h = cam.size
            uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
            rays_cam = np.stack([uu, vv, np.ones_like(uu)], axis=-1) @ np.linalg.inv(cam.intrinsics).T
            rays_ego = rays_cam @ cam.ego_T_cam.rotation.T
            c = cam.ego_T_cam.translation
            dz = rays_ego[..., 2]
            ground = dz < -1e-6
            t = np.where(ground, -c[2] / np.where(ground, dz, -1.0), 0.0)
            pts_ego = c + t[..., None] * rays_ego
            dist = np.hypot(pts_ego[..., 0], pts_ego[..., 1])
            pts_map = map_T_ego.transform_points(pts_ego.reshape(-1, 3))[:, :2].reshape(h, w, 2)
            uv = ((pts_map - origin) / self._res).astype(np.float32)
            colour = cv2.remap(
                tex,
                uv[..., 0],
                uv[..., 1],
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=GROUND,
            ).astype(np.float64)
            fade = np.clip((dist - 35.0) / 45.0, 0.0, 1.0)[..., None]
            img = colour * (1 - fade) + HAZE * fade
            sky_t = np.clip(vv / h, 0, 1)[..., None]
            sky = SKY * (1 - sky_t) + HAZE * sky_t
            img = np.where(ground[..., None], img, sky)
            img += rng.normal(0.0, 3.0, size=img.shape)
            images.append(np.clip(img, 0, 255).astype(np.uint8))
        return images


def _dashes(line: LineString, dash_m: float, gap_m: float) -> list[LineString]:
    out = []
    s = 0.0
    while s < line.length:
        piece = shapely.ops.substring(line, s, min(s + dash_m, line.length))
        if piece.geom_type == "LineString" and piece.length > 0:
            out.append(piece)
        s += dash_m + gap_m
    return out
