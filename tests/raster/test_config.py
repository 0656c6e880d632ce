"""RasterConfig validation (each message names the value that failed), the CLI's use of it, and the
worker's context cache (one context per run, bounded, released by the driver)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import zarr
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.errors import ConfigError
from sdprep.frames.tile import TileSpec
from sdprep.raster import RasterConfig
from sdprep.raster.config import RenderJob
from sdprep.raster.worker import MAX_CONTEXTS, cached_runs, install_context, release_context


def make(**kw):
    base = {"dataset": "nuscenes", "dataroot": Path("d"), "align_dir": None, "store": Path("s.zarr")}
    return RasterConfig(**{**base, **kw})


@pytest.mark.parametrize(
    ("field", "value", "option"),
    [
        ("shard_size", 0, "--shard-size"),
        ("workers", 0, "--workers"),
        ("frame_stride", -1, "--stride"),
        ("sd_margin_px", -2, "--sd-margin"),
        ("sd_width_m", 0.0, "--sd-width"),
        ("divider_width_m", -1.5, "--divider-width"),
        ("divider_width_m", math.nan, "--divider-width"),
    ],
)
def test_a_bad_number_is_named_with_its_option_and_value(field, value, option):
    with pytest.raises(ConfigError) as err:
        make(**{field: value})
    message = str(err.value)
    assert f"{field} ({option})" in message and f"got {value!r}" in message
    assert "\n" not in message
    # only the failing value is named: the other numbers are fine
    others = {"shard_size", "workers", "frame_stride", "sd_margin_px", "sd_width_m", "divider_width_m"}
    assert not [f for f in others - {field} if f in message]


def test_bad_sd_channels_and_dataset_are_named():
    with pytest.raises(
        ConfigError, match=r"unknown channel\(s\) 'bogus', 'lanes'; use 'road' or the classes"
    ):
        make(sd_channels=("road", "bogus", "primary", "lanes"))
    with pytest.raises(ConfigError, match=r"sd_channels \(--sd-channels\) is empty"):
        make(sd_channels=())
    with pytest.raises(ConfigError, match="dataset 'kitti' is unknown; use one of nuscenes, av2"):
        make(dataset="kitti")
    # every road class of the OSM class table is a channel (sdprep/osm/classes.py)
    make(sd_channels=("road", "motorway", "trunk", "primary", "secondary", "tertiary", "minor", "service"))


def test_cli_refuses_bad_values_with_the_library_message(tmp_path):
    base = ["rasterize", "--dataroot", str(tmp_path), "--store", str(tmp_path / "s.zarr")]
    for extra, expected in (
        (["--shard-size", "0"], "shard_size (--shard-size) must be a whole number >= 1, got 0"),
        (["--sd-channels", "road, bogus"], "unknown channel(s) 'bogus'"),
        (["--sd-margin", "-1"], "sd_margin_px (--sd-margin) must be >= 0 px, got -1"),
    ):
        result = CliRunner().invoke(cli, [*base, *extra])
        assert result.exit_code == 2, result.output
        assert expected in result.output and "Traceback" not in result.output


def job(store: Path, run_id: str, config_hash: str = "a" * 64) -> RenderJob:
    return RenderJob(
        dataset="nuscenes",
        dataroot="d",
        align_dir=None,
        store=str(store),
        tile=TileSpec(),
        sd_channels=("road",),
        sd_width_m=2.0,
        divider_width_m=2.0,
        sd_margin_px=0,
        config_hash=config_hash,
        run_id=run_id,
    )


def test_worker_contexts_are_one_per_run_and_bounded(tmp_path):
    stores = [tmp_path / f"{i}.zarr" for i in range(MAX_CONTEXTS + 2)]
    for store in stores:
        zarr.open_group(str(store), mode="w", zarr_format=3)
    # same config hash, other store: another run, so another context
    jobs = [job(store, run_id=str(i)) for i, store in enumerate(stores)]
    contexts = [install_context(j, {}) for j in jobs]
    try:
        assert cached_runs() == [j.key for j in jobs[-MAX_CONTEXTS:]]
        assert [str(c.root.store.root) for c in contexts] == [str(s) for s in stores]
        # the same store again, a new run of the same configuration: not the old context either
        again = job(stores[-1], run_id="again")
        assert again.key != jobs[-1].key
        install_context(again, {})
        assert cached_runs() == [jobs[-1].key, again.key]
        release_context(again)
        assert cached_runs() == [jobs[-1].key]
    finally:
        for j in jobs:
            release_context(j)
    assert cached_runs() == []


def test_two_runs_of_one_config_get_different_run_keys():
    cfg = make()
    a, b = RenderJob.for_run(cfg, "b" * 64), RenderJob.for_run(cfg, "b" * 64)
    assert a.key != b.key and a.key.config_hash == b.key.config_hash == "b" * 64
    assert a.key.store == "s.zarr" and a.key.dataroot == "d" and a.key.align_dir is None


def test_every_option_is_the_field_of_its_name_with_the_fields_default():
    """rasterize's options map onto RasterConfig by name (the tile from --range / --resolution): no
    hand-kept mapping or default in the CLI, and a new field without an option fails here."""
    from dataclasses import MISSING, fields

    from sdprep_cli.rasterize import rasterize as command

    params = {p.name: p for p in command.params if p.name != "help"}
    config = {f.name: f for f in fields(RasterConfig)}
    assert set(params) == (set(config) - {"tile"}) | {"tile_range", "resolution"}
    for name, f in config.items():
        if name != "tile" and f.default is not MISSING:
            shown = params[name].default
            # --sd-channels takes "a,b" (its callback splits it)
            assert (tuple(shown.split(",")) if name == "sd_channels" else shown) == f.default, name
    tile = TileSpec()
    assert params["tile_range"].default == (tile.x_min_m, tile.x_max_m, tile.y_min_m, tile.y_max_m)
    assert params["resolution"].default == tile.res_m_per_px
    # the options' defaults make the config's defaults
    given = {"dataset": "nuscenes", "dataroot": Path("d"), "store": "s.zarr"}
    defaults = {n: p.default for n, p in params.items() if n not in given}
    defaults["sd_channels"] = tuple(defaults["sd_channels"].split(","))  # the option's callback's work
    assert RasterConfig.from_options(**given, **defaults) == make(store="s.zarr")
