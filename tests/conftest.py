"""Shared fixtures: generated worlds (built once per session) and the real data in ../shared/data."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sdprep.synthetic import Misalignment, World, WorldConfig, build_world

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (``make test``: one process per core) torch runs one thread per process.

    Two processes of two OpenMP threads each on two cores spend their time waiting for each other;
    the variable is set before torch is imported and is inherited by the commands the tests run
    (``sdprep train``, ``torchrun``).
    """
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The modules marked ``slow`` (a minute or more each) first, the rest in their order.

    ``make test`` hands whole files to the two processes in collection order (``--dist loadfile``):
    the long files started first leave the many short ones to fill in behind them, so that both
    processes finish at about the same time instead of one running a long file alone at the end.
    """
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable: order kept within


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """../shared/data, or a clean skip where a user's clone has none."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present (a user's clone has none)")
    return SHARED_DATA


@pytest.fixture(scope="session")
def boston_world(tmp_path_factory: pytest.TempPathFactory) -> World:
    """A small Boston nuScenes world with an injected misalignment, all OSM formats."""
    cfg = WorldConfig(
        city="boston",
        seed=3,
        n_scenes=4,
        keyframes_per_scene=6,
        misalignment=Misalignment(6.0, -4.0, 0.4, 1.0),
        osm_formats=("osm", "osm.pbf", "osm.gz", "osm.bz2"),
        image_width_px=200,
    )
    return build_world(cfg, tmp_path_factory.mktemp("boston"))


@pytest.fixture(scope="session")
def onenorth_world(tmp_path_factory: pytest.TempPathFactory) -> World:
    """A small exactly aligned Singapore one-north world."""
    cfg = WorldConfig(city="onenorth", seed=5, n_scenes=3, keyframes_per_scene=4, image_width_px=160)
    return build_world(cfg, tmp_path_factory.mktemp("onenorth"))


@pytest.fixture(scope="session")
def av2_world(tmp_path_factory: pytest.TempPathFactory) -> World:
    """A small Argoverse 2 Pittsburgh world of three logs."""
    cfg = WorldConfig(dataset="av2", city="PIT", seed=7, n_scenes=3, keyframes_per_scene=4)
    return build_world(cfg, tmp_path_factory.mktemp("av2"))


@pytest.fixture(scope="session")
def boston_align(boston_world, tmp_path_factory) -> Path:
    """The align folder of ``sdprep align --refine`` of the Boston world's PBF extract."""
    from sdprep.synthetic.prepare import prepare_world

    out = tmp_path_factory.mktemp("boston_align")
    pbf = next(p for p in boston_world.osm_paths if p.name.endswith(".osm.pbf"))
    return prepare_world(boston_world, out, (), osm=pbf).align_dir
