"""The dataset adapters: registry, what each owns, and av2 log discovery through symbolic links."""

from __future__ import annotations

import shutil

import pytest

from sdprep.datasets import DATASET_NAMES, get_adapter
from sdprep.datasets.av2 import map_archives
from sdprep.errors import ConfigError, InputFileError


def test_registry_names_and_unknown_dataset():
    assert DATASET_NAMES == ("nuscenes", "av2")
    with pytest.raises(ConfigError, match="unknown dataset 'kitti'; known: nuscenes, av2"):
        get_adapter("kitti")


def test_gt_channels_are_the_papers_classes_in_store_order():
    # docs/contract.md section 4: nuScenes lane, road_segment, lane_divider, road_divider; av2 paper Table 2
    assert get_adapter("nuscenes").gt_channels == ("lane", "road_segment", "lane_divider", "road_divider")
    assert get_adapter("av2").gt_channels[:2] == ("drivable_area", "road_boundary")
    for name in DATASET_NAMES:
        adapter = get_adapter(name)
        assert set(adapter.road_channels) <= set(adapter.gt_channels)


def test_nuscenes_gt_layers_hold_the_map_records(boston_world):
    from nuscenes.map_expansion.map_api import NuScenesMap

    layers = get_adapter("nuscenes").gt_layers(boston_world.dataroot, "boston-seaport", 2.0)
    nmap = NuScenesMap(dataroot=str(boston_world.dataroot), map_name="boston-seaport")
    assert [layer.name for layer in layers.layers] == list(get_adapter("nuscenes").gt_channels)
    by_name = {layer.name: layer for layer in layers.layers}
    # every divider record of the devkit's map is one or more parts of the line layer
    assert len(by_name["road_divider"].parts) >= len(nmap.road_divider) > 0
    assert len(by_name["lane"].parts) >= len(nmap.lane) > 0


def test_nuscenes_map_box_is_the_devkit_canvas_and_av2_needs_a_surface():
    nus = get_adapter("nuscenes")
    city = nus.city("boston")
    x0, y0, x1, y1 = nus.map_box(city, None, 10.0)
    # nuscenes-devkit 1.2.0 map_api.py: boston-seaport canvas 2979.5 x 2118.1 m
    assert (x0, y0) == (-10.0, -10.0) and x1 == pytest.approx(2989.5) and y1 == pytest.approx(2128.1)
    with pytest.raises(ConfigError, match="--dataroot"):
        get_adapter("av2").map_box(get_adapter("av2").city("PIT"), None, 10.0)


def test_projection_methods_per_dataset():
    assert get_adapter("nuscenes").projection_method("paper") == "paper"
    assert get_adapter("av2").projection_method("mercator") == "utm"
    with pytest.raises(ConfigError, match="nuScenes only"):
        get_adapter("av2").projection_method("paper")


def test_symlinked_av2_logs_are_seen_by_align_and_rasterize_alike(av2_world, tmp_path):
    """A dataroot whose split folder holds symbolic links to logs stored elsewhere (a common layout)."""
    real = tmp_path / "disk"
    shutil.copytree(av2_world.dataroot, real)
    root = tmp_path / "dataroot"
    for split_dir in sorted(p for p in real.iterdir() if p.is_dir()):
        (root / split_dir.name).mkdir(parents=True)
        for log in sorted(split_dir.iterdir()):
            (root / split_dir.name / log.name).symlink_to(log, target_is_directory=True)
    adapter = get_adapter("av2")
    logs = {
        s.token.rsplit("_", 1)[0]
        for split in ("train", "val")
        for s in adapter.load_samples(root, split, None, None, 1)
    }
    archives = map_archives(root, "PIT")
    archive_logs = {p.parent.parent.name for p in archives}
    assert logs == archive_logs and len(logs) == 3
    assert all(str(p).startswith(str(root)) for p in archives)
    # the road surface through the links equals the one of the real folders
    assert len(adapter.road_surface(root, "PIT").polygons) == len(adapter.road_surface(real, "PIT").polygons)


def test_a_link_back_up_the_tree_is_walked_once(av2_world, tmp_path):
    root = tmp_path / "dataroot"
    shutil.copytree(av2_world.dataroot, root)
    (root / "train" / "loop").symlink_to(root, target_is_directory=True)
    assert len(map_archives(root, "PIT")) == 3


def test_no_archive_of_the_city_names_the_layout(av2_world):
    with pytest.raises(InputFileError, match="no av2 log map archive of city MIA .*log_map_archive_"):
        map_archives(av2_world.dataroot, "MIA")
