from __future__ import annotations

import pytest

from sdprep.align import AlignConfig, align_city


@pytest.fixture(scope="session")
def boston_align(boston_world, tmp_path_factory):
    out = tmp_path_factory.mktemp("boston_align")
    align_city(
        AlignConfig(
            dataset="nuscenes",
            city="boston",
            dataroot=boston_world.dataroot,
            osm=boston_world.osm_paths[1],
            out=out,
            refine=True,
        )
    )
    return out
