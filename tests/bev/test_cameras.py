"""The store's camera cache: written by rasterize, read by the Dataset, equal to the reference resize.

The reference is computed here with cv2 directly (full decode + INTER_AREA to 128 x 352, intrinsics
scaled by the size ratio), not through sdprep's own resize.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.bev.dataset import IMAGE_MEAN, IMAGE_STD, StoreDataset
from sdprep.bev.loader import make_loader
from sdprep.errors import InputFileError
from sdprep.raster.job import RasterConfig, rasterize
from sdprep.store import open_store
from sdprep.store.zarr_store import read_done

H, W = 128, 352  # the paper's camera input (LSS), written out independently of sdprep's constant


def reference(path: Path) -> tuple[np.ndarray, float, float]:
    """BGR (H, W, 3) by full decode + INTER_AREA, and the (sx, sy) intrinsics scale."""
    img = cv2.imread(str(path))
    assert img is not None, path
    return cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA), W / img.shape[1], H / img.shape[0]


@pytest.fixture(scope="module")
def stores(boston_world, boston_align, tmp_path_factory) -> dict[str, Path]:
    """The Boston world's mini_train split: the exact cache (full decode, raw zstd), the default
    cache (scaled decode, JPEG in the store) and no cache."""
    out = tmp_path_factory.mktemp("cam_stores")
    base = dict(dataset="nuscenes", dataroot=boston_world.dataroot, align_dir=boston_align, shard_size=4)
    cached, default, plain = out / "cached.zarr", out / "default.zarr", out / "plain.zarr"
    exact = dict(camera_decode="full", camera_storage="zstd")
    rasterize(RasterConfig(store=cached, **exact, **base))  # type: ignore[arg-type]
    rasterize(RasterConfig(store=default, **base))  # type: ignore[arg-type]
    rasterize(RasterConfig(store=plain, camera_cache=False, **base))  # type: ignore[arg-type]
    return {"cached": cached, "default": default, "plain": plain}


def test_cache_is_the_reference_resize(stores, boston_world):
    root, manifest = open_store(stores["cached"])
    assert manifest.camera_cache is not None
    assert (manifest.camera_cache.height_px, manifest.camera_cache.width_px) == (H, W)
    assert manifest.camera_cache.to_dict() == {
        "height_px": H,
        "width_px": W,
        "interpolation": "INTER_AREA",
        "decode": "full",
        "storage": "zstd",
    }
    images = np.asarray(root["cam_image"][:])
    src_hw = np.asarray(root["cam_image_src_hw"][:])
    paths = np.asarray(root["cam_path"][:])
    assert images.shape == (manifest.n_samples, len(manifest.camera_channels), H, W, 3)
    assert root["cam_image"].shards[0] == 4  # shards along the sample axis, like the tiles
    for (i, c), rel in np.ndenumerate(paths):
        ref, _, _ = reference(boston_world.dataroot / str(rel))
        np.testing.assert_array_equal(images[i, c], ref)
        full = cv2.imread(str(boston_world.dataroot / str(rel)))
        assert tuple(src_hw[i, c]) == full.shape[:2]


def test_dataset_from_cache_equals_dataset_from_jpegs(stores, boston_world):
    cached = StoreDataset(stores["cached"], cameras=True)
    jpeg = StoreDataset(stores["cached"], cameras=True, use_camera_cache=False)
    plain = StoreDataset(stores["plain"], cameras=True)
    assert cached.cached and not jpeg.cached and not plain.cached
    root = open_store(stores["cached"]).root
    for k in (0, 5, len(cached) - 1):
        a, b, p = cached[k], jpeg[k], plain[k]
        for key in ("images", "intrinsics", "sensor_to_ego"):
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
            torch.testing.assert_close(a[key], p[key], rtol=0, atol=0)
        # the hand reference: RGB, /255, ImageNet mean / std; intrinsics scaled per axis
        rel = str(root["cam_path"][k, 0])
        ref, sx, sy = reference(boston_world.dataroot / rel)
        want = (ref[:, :, ::-1].astype(np.float32) / 255.0 - IMAGE_MEAN) / IMAGE_STD
        np.testing.assert_allclose(a["images"][0].numpy(), want.transpose(2, 0, 1), atol=1e-6)
        k0 = np.asarray(root["cam_intrinsics"][k, 0])
        np.testing.assert_allclose(a["intrinsics"][0].numpy(), k0 * [[sx], [sy], [1.0]], rtol=1e-6)
    # batches through the loader (shared-memory float32 images) equal the items
    batch = next(iter(make_loader(cached, batch_size=3, num_workers=1, shuffle=False)))
    for b, i in enumerate(batch["index"].tolist()):
        torch.testing.assert_close(batch["images"][b], jpeg[i]["images"], rtol=0, atol=0)
        torch.testing.assert_close(batch["intrinsics"][b], jpeg[i]["intrinsics"], rtol=0, atol=0)


def test_default_cache_is_jpeg_in_the_store_close_to_the_reference(stores, boston_world):
    root, manifest = open_store(stores["default"])
    assert manifest.camera_cache is not None
    assert (manifest.camera_cache.decode, manifest.camera_cache.storage) == ("scaled", "jpeg95")
    assert manifest.camera_cache.interpolation == "INTER_LINEAR+INTER_AREA"  # the two-step resize
    assert "cam_jpeg" in root and "cam_image" not in root
    ds = StoreDataset(stores["default"], cameras=True)
    exact = StoreDataset(stores["cached"], cameras=True)
    assert ds.cached
    paths = np.asarray(root["cam_path"][:])
    jpegs = np.asarray(root["cam_jpeg"][:])
    diffs = []
    for k in (0, len(ds) - 1):
        a, b = ds[k], exact[k]
        for key in ("intrinsics", "sensor_to_ego"):  # calibration untouched by the image codec
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
        for c in range(paths.shape[1]):
            ref, _, _ = reference(boston_world.dataroot / str(paths[k, c]))
            stored = cv2.imdecode(np.frombuffer(jpegs[k, c], np.uint8), cv2.IMREAD_COLOR)
            assert stored.shape == (H, W, 3)
            # the Dataset's floats are the stored JPEG decoded, RGB, normalised
            want = (stored[:, :, ::-1].astype(np.float32) / 255.0 - IMAGE_MEAN) / IMAGE_STD
            np.testing.assert_allclose(a["images"][c].numpy(), want.transpose(2, 0, 1), atol=1e-6)
            diffs.append(np.abs(stored.astype(int) - ref.astype(int)).mean())
    assert 0 < max(diffs) < 2.0  # lossy, and close: docs/model.md has the measured difference


def test_stores_written_before_the_storage_field_read_as_raw_pixels(stores, tmp_path):
    import shutil

    import zarr

    old = tmp_path / "old.zarr"
    shutil.copytree(stores["cached"], old)
    group = zarr.open_group(old, mode="r+", zarr_format=3)
    doc = dict(group.attrs["sdprep"])
    doc["camera_cache"] = {k: v for k, v in doc["camera_cache"].items() if k != "storage"}
    group.attrs["sdprep"] = doc
    manifest = open_store(old).manifest
    assert manifest.camera_cache is not None and manifest.camera_cache.storage == "zstd"
    a, b = StoreDataset(old, cameras=True)[1], StoreDataset(stores["cached"], cameras=True)[1]
    assert StoreDataset(old, cameras=True).cached
    torch.testing.assert_close(a["images"], b["images"], rtol=0, atol=0)


def test_decode_factor_is_the_largest_libjpeg_scale_covering_the_input():
    from sdprep.raster.cameras import decode_factor

    assert decode_factor((900, 1600), "full") == 1
    assert decode_factor((900, 1600), "scaled") == 2  # nuScenes: 800 x 450 >= 2 x (352 x 128)
    assert decode_factor((1550, 2048), "scaled") == 2  # av2 ring: 1024 x 775
    assert decode_factor((2048, 1550), "scaled") == 2  # av2 front (portrait): 775 wide >= 704
    assert decode_factor((900, 1600), "reduced_4") == 4  # 400 x 225 covers 352 x 128 once
    assert decode_factor((900, 1600), "reduced_8") == 1  # 200 x 112 would not: decoded in full
    assert decode_factor((3600, 6400), "scaled") == 8
    assert decode_factor((200, 400), "scaled") == decode_factor((200, 400), "reduced_2") == 1


def test_scaled_decode_of_real_nuscenes_jpegs_is_within_one_grey_level(shared_data):
    from sdprep.raster.cameras import read_camera

    paths = sorted((shared_data / "nuscenes-cameras").glob("*/*.jpg"))
    assert len(paths) == 6, paths
    diffs = []
    for path in paths:
        ref, _, _ = reference(path)
        img, hw = read_camera(path, "scaled")
        assert hw == (900, 1600)
        diffs.append(np.abs(img.astype(int) - ref.astype(int)).mean())
    assert np.mean(diffs) <= 1.0, diffs  # docs/model.md: the tolerance of the scaled decode


def test_reduced_decode_is_within_the_documented_tolerance(tmp_path):
    from sdprep.raster.cameras import read_camera, resized_intrinsics

    # a 1600 x 900 photo-like JPEG (nuScenes' size): smooth shading, hard edges, sensor noise
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:900, 0:1600]
    img = np.stack([xx / 7 % 256, yy / 4 % 256, (xx + yy) / 10 % 256], axis=-1)
    cv2.line(img, (0, 600), (1600, 450), (255, 255, 255), 9)
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    path = tmp_path / "cam.jpg"
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 90])
    ref, sx, sy = reference(path)
    full, full_hw = read_camera(path, "full")
    np.testing.assert_array_equal(full, ref)
    reduced, reduced_hw = read_camera(path, "reduced_2")
    assert full_hw == reduced_hw == (900, 1600)  # the intrinsics scale by the full image's size
    diff = np.abs(full.astype(int) - reduced.astype(int))
    assert diff.mean() < 1.0  # docs/model.md: reduced_2 within 1 grey level mean abs difference
    # scaled: the half-size decode, INTER_LINEAR to twice the input, then 2 x 2 INTER_AREA
    half = cv2.imread(str(path), cv2.IMREAD_REDUCED_COLOR_2)
    assert half.shape[:2] == (450, 800)
    twice = cv2.resize(half, (2 * W, 2 * H), interpolation=cv2.INTER_LINEAR)
    scaled, scaled_hw = read_camera(path, "scaled")
    assert scaled_hw == (900, 1600)
    np.testing.assert_array_equal(scaled, cv2.resize(twice, (W, H), interpolation=cv2.INTER_AREA))
    assert np.abs(full.astype(int) - scaled.astype(int)).mean() < 1.0  # the same tolerance
    k = np.array([[[1266.4, 0.0, 816.3], [0.0, 1266.4, 491.5], [0.0, 0.0, 1.0]]], np.float32)
    np.testing.assert_allclose(
        resized_intrinsics(k, np.array([full_hw]))[0], k[0] * [[sx], [sy], [1]], rtol=1e-6
    )
    # a source smaller than twice the input is decoded in full (half size would be upsampled)
    small = tmp_path / "small.jpg"
    cv2.imwrite(str(small), img[:300, :600])
    np.testing.assert_array_equal(read_camera(small, "reduced_2")[0], reference(small)[0])


@pytest.mark.parametrize(
    ("src_hw", "mid_hw"),
    [
        ((450, 800), (256, 704)),  # nuScenes at 1/2: 2 x 2 (3.5 and 2.3 times the input)
        ((775, 1024), (768, 704)),  # av2 ring at 1/2: 6 x 2 (6.05 and 2.9 times)
        ((1024, 775), (1024, 704)),  # av2 front (portrait) at 1/2: 8 x 2, no shrink in y
        ((256, 704), None),  # already twice the input: INTER_AREA 2 x 2 alone
        ((200, 800), None),  # under twice the input in y: INTER_AREA alone, as the reference
    ],
)
def test_two_step_resize_shrinks_by_under_two_then_by_an_integer(src_hw, mid_hw):
    from sdprep.raster.cameras import resize_for_model

    rng = np.random.default_rng(1)
    # smooth content with an edge (a photo's statistics, not noise, which no resize can keep)
    yy, xx = np.mgrid[0 : src_hw[0], 0 : src_hw[1]]
    img = np.stack([xx * 255 // src_hw[1], yy * 255 // src_hw[0], (xx // 37 + yy // 23) % 2 * 200], -1)
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    out = resize_for_model(img, two_step=True)
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    area = cv2.resize(img, (W, H), interpolation=cv2.INTER_AREA)
    if mid_hw is None:
        np.testing.assert_array_equal(out, area)
    else:
        mid = cv2.resize(img, mid_hw[::-1], interpolation=cv2.INTER_LINEAR)
        np.testing.assert_array_equal(out, cv2.resize(mid, (W, H), interpolation=cv2.INTER_AREA))
        assert np.abs(out.astype(int) - area.astype(int)).mean() < 1.0  # docs/model.md's tolerance
    np.testing.assert_array_equal(resize_for_model(img), area)  # without two_step: the reference


def test_no_camera_cache_leaves_the_store_as_before(stores):
    root, manifest = open_store(stores["plain"])
    assert manifest.camera_cache is None and "camera_cache" not in manifest.to_dict()
    assert "cam_image" not in root and "cam_image_src_hw" not in root
    cached_root, cached = open_store(stores["cached"])
    assert cached.config_hash != manifest.config_hash  # the cache enters the hash only when on
    for name in ("sd", "gt", "pose", "cam_path", "cam_intrinsics", "done"):
        np.testing.assert_array_equal(np.asarray(root[name][:]), np.asarray(cached_root[name][:]))


def test_samples_whose_images_are_absent_get_no_cache_and_a_note(av2_world, tmp_path):
    # the generated av2 world has camera calibrations but no images (as an av2 root of maps and poses)
    from sdprep.synthetic.prepare import prepare_world

    align = prepare_world(av2_world, tmp_path, []).align_dir
    base = dict(dataset="av2", dataroot=av2_world.dataroot, align_dir=align, split="train")
    summary = rasterize(RasterConfig(store=tmp_path / "s.zarr", **base))  # type: ignore[arg-type]
    assert any(n.startswith("no camera cache: camera image") for n in summary.notes), summary.notes
    root, manifest = open_store(tmp_path / "s.zarr")
    assert manifest.camera_channels and manifest.camera_cache is None
    assert "cam_image" not in root and "camera_cache" not in dict(root.attrs["sdprep"])
    # asked for explicitly, the cache needs the images: one line naming the file and the way out
    with pytest.raises(
        InputFileError, match=r"\.jpg not found: restore the file, or rasterize with --no-camera"
    ):
        rasterize(RasterConfig(store=tmp_path / "t.zarr", camera_cache=True, **base))  # type: ignore[arg-type]


def test_cli_flag_and_resume_with_the_cache(stores, boston_world, boston_align, tmp_path):
    store = tmp_path / "s.zarr"
    args = ["rasterize", "--dataroot", str(boston_world.dataroot), "--align", str(boston_align)]
    res = CliRunner().invoke(cli, [*args, "--store", str(store), "--shard-size", "4", "--no-camera-cache"])
    assert res.exit_code == 0, res.output
    assert open_store(store).manifest.camera_cache is None
    # a cached store whose shard 1 was torn: resume redoes that shard and it equals the clean store
    torn = tmp_path / "torn.zarr"
    base = dict(dataset="nuscenes", dataroot=boston_world.dataroot, align_dir=boston_align, shard_size=4)
    summary = rasterize(RasterConfig(store=torn, **base))  # type: ignore[arg-type]
    assert summary.camera_bytes_per_sample > 0 and summary.bytes_per_sample <= 8 * 1024  # tiles apart
    assert any(line.startswith("camera cache: ") for line in summary.lines())
    root = open_store(torn, mode="r+").root
    root["done"][4:8] = False
    root["cam_jpeg"][4:8] = np.full((4, root["cam_jpeg"].shape[1]), b"", dtype=object)
    rasterize(RasterConfig(store=torn, resume=True, **base))  # type: ignore[arg-type]
    assert read_done(open_store(torn).root).all()
    clean = np.asarray(open_store(stores["default"]).root["cam_jpeg"][:])
    assert np.asarray(open_store(torn).root["cam_jpeg"][:]).tolist() == clean.tolist()
    # the cached store cannot be resumed with --no-camera-cache or another decode (another config
    # hash), and the refusal says what differs
    with pytest.raises(InputFileError, match="another configuration .*camera_cache .* vs absent"):
        rasterize(RasterConfig(store=torn, resume=True, camera_cache=False, **base))  # type: ignore[arg-type]
    with pytest.raises(InputFileError) as refused:
        rasterize(RasterConfig(store=torn, resume=True, camera_decode="full", **base))  # type: ignore[arg-type]
    line = str(refused.value)
    assert 'camera_cache.decode "scaled" vs "full"' in line and "\n" not in line
    assert 'camera_cache.interpolation "INTER_LINEAR+INTER_AREA" vs "INTER_AREA"' in line


def test_missing_camera_image_names_the_file_and_the_flag(boston_world, boston_align, tmp_path):
    import shutil

    root = tmp_path / "world"
    shutil.copytree(boston_world.dataroot, root)
    victim = next(root.glob("samples/CAM_FRONT/*.jpg"))
    victim.unlink()
    cfg = RasterConfig(dataset="nuscenes", dataroot=root, align_dir=boston_align, store=tmp_path / "s.zarr")
    with pytest.raises(InputFileError, match=f"{victim.name}.*--no-camera-cache"):
        rasterize(cfg)


# --camera-fit: LSS's resize and crop (Philion & Fidler 2020, their data.py sample_augmentation with
# train=False), written out here from their recipe: resize = max(128 / h, 352 / w), crop rows from
# int((1 - mean((0.0, 0.22))) * newH) - 128, columns centred
def lss_crop(h: int, w: int) -> tuple[float, float, int, int]:
    """(x scale, y scale, crop left, crop top) of LSS's evaluation fit of an h x w image."""
    resize = max(H / h, W / w)
    new_w, new_h = max(int(w * resize), W), max(int(h * resize), H)
    return new_w / w, new_h / h, (new_w - W) // 2, int((1 - 0.11) * new_h) - H


def test_lss_fit_of_a_nuscenes_image_is_48_rows_off_the_top_22_off_the_bottom():
    from sdprep.raster.cameras import fit_geometry

    geo = fit_geometry((900, 1600), "lss")
    assert geo.resized_hw == (198, 352) and (geo.top, geo.left) == (48, 0)
    assert geo.resized_hw[0] - geo.top - H == 22
    sx, sy, left, top = lss_crop(900, 1600)
    assert (sx, sy, left, top) == (0.22, 0.22, 0, 48)
    assert fit_geometry((900, 1600), "squash").resized_hw == (H, W)


@pytest.fixture(scope="module")
def fit_stores(boston_world, boston_align, tmp_path_factory) -> dict[str, Path]:
    """Stores of the Boston world with --camera-fit lss (cache: raw zstd of a full decode; and no
    cache) and squash (no cache), over a dataroot whose sample-0 CAM_FRONT shows markers."""
    import os
    import shutil

    out = tmp_path_factory.mktemp("fit")
    root = out / "dataroot"
    shutil.copytree(boston_world.dataroot, root, copy_function=os.symlink)
    base = dict(dataset="nuscenes", dataroot=root, align_dir=boston_align, shard_size=4)
    plain = out / "probe.zarr"
    rasterize(RasterConfig(store=plain, camera_cache=False, **base))  # type: ignore[arg-type]
    r = open_store(plain).root
    c = list(open_store(plain).manifest.camera_channels).index("CAM_FRONT")
    rel = str(r["cam_path"][0, c])
    k, t = np.asarray(r["cam_intrinsics"][0, c]), np.asarray(r["cam_sensor_to_ego"][0, c])
    src = cv2.imread(str(root / rel))
    h, w = src.shape[:2]
    # ground points ahead, projected with the full-size intrinsics: pixel = K R^T (p - t) / z
    pts = np.array([[x, y, 0.0] for x in (6.0, 9.0, 14.0, 25.0) for y in (-3.0, 0.0, 3.0)])
    cam = (pts - t[:3, 3]) @ t[:3, :3]
    uv = (cam @ k.T)[:, :2] / cam[:, 2:3]
    img = np.full((h, w, 3), 60, np.uint8)
    radius = max(2.0, w / 90)
    yy, xx = np.mgrid[0:h, 0:w]
    for u, v in uv:  # discs centred on the point's continuous pixel position (centre of pixel i: i + 0.5)
        img[np.hypot(xx + 0.5 - u, yy + 0.5 - v) <= radius] = 255
    (root / rel).unlink()
    cv2.imwrite(str(root / rel), img, [cv2.IMWRITE_JPEG_QUALITY, 100])
    np.save(out / "pts.npy", pts)
    stores = {"pts": out / "pts.npy"}
    for name, extra in {
        "lss-cache": dict(camera_fit="lss", camera_decode="full", camera_storage="zstd"),
        "lss-plain": dict(camera_fit="lss", camera_cache=False),
        "squash-plain": dict(camera_fit="squash", camera_cache=False),
    }.items():
        stores[name] = out / f"{name}.zarr"
        rasterize(RasterConfig(store=stores[name], **extra, **base))  # type: ignore[arg-type]
    return stores


@pytest.mark.parametrize("which", ["lss-cache", "lss-plain", "squash-plain"])
def test_fitted_image_and_intrinsics_agree_on_projected_ground_points(fit_stores, which):
    from sdprep.verify.camera import project

    ds = StoreDataset(fit_stores[which], cameras=True)
    assert ds.manifest.camera_fit == which.split("-")[0]
    c = ds.manifest.camera_channels.index("CAM_FRONT")
    item = ds[0]
    img = (item["images"][c].numpy().transpose(1, 2, 0) * IMAGE_STD + IMAGE_MEAN).mean(axis=2)
    uv, depth = project(
        np.load(fit_stores["pts"]), item["intrinsics"][c].numpy(), item["sensor_to_ego"][c].numpy()
    )
    inside = (depth > 0) & (uv[:, 0] > 8) & (uv[:, 0] < W - 8) & (uv[:, 1] > 8) & (uv[:, 1] < H - 8)
    assert inside.sum() >= 4, uv
    bright = np.clip(img - img.min(), 0, None)
    for u, v in uv[inside]:
        r0, c0 = int(v), int(u)
        win = bright[r0 - 6 : r0 + 7, c0 - 6 : c0 + 7]
        rows, cols = np.mgrid[r0 - 6 : r0 + 7, c0 - 6 : c0 + 7]
        cu = ((cols + 0.5) * win).sum() / win.sum()  # the marker's centroid, pixel centres at i + 0.5
        cv = ((rows + 0.5) * win).sum() / win.sum()
        assert abs(cu - u) <= 0.5 and abs(cv - v) <= 0.5, (which, (u, v), (cu, cv))


def test_camera_fit_is_in_the_manifest_and_the_config_hash(fit_stores):
    lss, squash = (open_store(fit_stores[n]).manifest for n in ("lss-plain", "squash-plain"))
    assert (lss.camera_fit, squash.camera_fit) == ("lss", "squash")
    assert open_store(fit_stores["lss-plain"]).root.attrs["sdprep"]["camera_fit"] == "lss"
    # squash, the default, is the key's absence: such a store keeps the manifest it always had
    assert "camera_fit" not in open_store(fit_stores["squash-plain"]).root.attrs["sdprep"]
    assert lss.config_hash != squash.config_hash


def test_cli_camera_fit_is_recorded_and_a_resume_with_the_other_fit_is_refused(
    boston_world, boston_align, tmp_path
):
    store = tmp_path / "lss.zarr"
    args = ["rasterize", "--dataroot", str(boston_world.dataroot), "--align", str(boston_align)]
    args += ["--store", str(store), "--shard-size", "4", "--no-camera-cache"]
    res = CliRunner().invoke(cli, [*args, "--camera-fit", "lss"])
    assert res.exit_code == 0, res.output
    assert open_store(store).manifest.camera_fit == "lss"
    res = CliRunner().invoke(cli, [*args, "--resume"])  # the default fit, squash
    assert res.exit_code == 2 and 'camera_fit "lss" vs absent' in res.output, res.output
    res = CliRunner().invoke(cli, [*args, "--camera-fit", "crop"])
    assert res.exit_code == 2 and "'crop' is not one of 'squash', 'lss'" in res.output, res.output
