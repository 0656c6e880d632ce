"""``sdprep demo``: build a small synthetic world and run every pipeline stage that exists.

The stages are library calls (:class:`~sdprep.synthetic.demo.DemoConfig`,
:func:`~sdprep.synthetic.prepare.prepare_world`, :func:`~sdprep.synthetic.demo.train_and_evaluate`);
this module prints what each made, from the typed results (alignment record, raster summary, verify report).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING

import click
from sdprep_cli.options import city_option, config_option, handle_errors

from sdprep.synthetic.demo import DEMO_MISALIGNMENT, DEMO_SPLITS, DemoConfig, train_and_evaluate
from sdprep.synthetic.world import WORLD_FILE, Misalignment, World, WorldConfig, build_world

if TYPE_CHECKING:
    from sdprep.align.pipeline import AlignResult
    from sdprep.pipeline import PreparedStores
    from sdprep.records import ResidualStats

INDENT = "      "


def _echo(line: str) -> None:
    click.echo(INDENT + line)


@click.command()
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("sdprep-demo"),
    show_default=True,
    help="Folder for everything the demo writes (replaced if it holds a demo).",
)
@city_option
@config_option("--seed", config=WorldConfig, field="seed", type=int, help="Seed of the synthetic world.")
@config_option(
    "--scenes",
    config=WorldConfig,
    field="n_scenes",
    type=click.IntRange(2, 10),  # a v1.0-mini world: 8 mini_train + 2 mini_val scene names
    help="Scenes in the v1.0-mini world (12 keyframes each).",
)
@click.option(
    "--offset",
    nargs=2,
    type=float,
    default=(DEMO_MISALIGNMENT.dx_m, DEMO_MISALIGNMENT.dy_m),
    show_default=True,
    metavar="DX DY",
    help="Misalignment injected into the OSM extract, metres (what `align --refine` must recover).",
)
@click.option(
    "--rotation",
    type=float,
    default=DEMO_MISALIGNMENT.yaw_deg,
    show_default=True,
    metavar="DEG",
    help="Rotation injected into the OSM extract, degrees.",
)
@config_option(
    "--train-minutes",
    config=DemoConfig,
    field="train_minutes",
    type=float,
    help="CPU minutes for the short BLOS-BEV (concat) training at the end.",
)
@handle_errors
def demo(
    out_dir: Path,
    city: str,
    seed: int,
    scenes: int,
    offset: tuple[float, float],
    rotation: float,
    train_minutes: float,
) -> None:
    """Build a synthetic nuScenes world (no downloads) and run the pipeline on it.

    The world is a nuScenes v1.0-mini dataroot (13 tables, six rendered cameras and LIDAR_TOP per
    keyframe, map expansion v1.3) plus an OSM extract (XML and PBF) of the same streets, placed in
    CITY's map frame with a known misalignment recorded in world.json. Then align --refine,
    rasterize (mini_train, mini_val), verify, and a short train / evaluate of BLOS-BEV (concat).

    Example: sdprep demo --out /tmp/demo --city onenorth
    """
    misalignment = Misalignment(offset[0], offset[1], rotation, DEMO_MISALIGNMENT.scale)
    world_cfg = WorldConfig(city=city, seed=seed, n_scenes=scenes, misalignment=misalignment)
    cfg = DemoConfig(out=out_dir, world=world_cfg, train_minutes=train_minutes)
    cfg.check_out()
    world = _build(cfg)
    prepared = _align_and_rasterize(cfg, world)
    _verify(cfg, prepared)
    train_dir = _train(cfg, prepared)
    _print_written(cfg, world, prepared, train_dir)


def _build(cfg: DemoConfig) -> World:
    """[1/5]: the world."""
    t0 = time.perf_counter()
    click.echo(
        f"[1/5] building a synthetic {cfg.city_name} world ({cfg.world.n_scenes} scenes) in "
        f"{cfg.world_dir} ..."
    )
    world = build_world(cfg.world, cfg.world_dir, overwrite=True, progress=True)
    counts = world.truth["osm_counts"]
    _echo(
        f"{world.truth['n_samples']} keyframes, {counts['ways']} OSM ways ({counts['road_ways']} roads) "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return world


def _align_and_rasterize(cfg: DemoConfig, world: World) -> PreparedStores:
    """[2/5] and [3/5]: align --refine, then the stores (the alignment printed in between)."""
    # the stages' driver loads zarr: imported when the demo runs, so `sdprep --help` stays quick
    from sdprep.synthetic.prepare import prepare_world

    click.echo(f"[2/5] sdprep align --refine: OSM extract -> {cfg.city_name} map frame ...")

    def aligned(result: AlignResult) -> None:
        _print_alignment(result, world)
        click.echo(
            f"[3/5] sdprep rasterize: SD tiles + GT masks of {' and '.join(DEMO_SPLITS)} -> zarr stores ..."
        )

    prepared = prepare_world(
        world, cfg.out, DEMO_SPLITS, refine=True, on_aligned=aligned, workers=cfg.raster_workers
    )
    for split, s in prepared.summaries.items():
        rate = s.rendered / s.seconds if s.seconds > 0 else float("nan")
        _echo(
            f"{split}: {s.n_samples} samples in {s.store}; {rate:.0f} samples/s, "
            f"{s.bytes_per_sample / 1024:.1f} KB/sample on disk, {s.n_files} files"
        )
    return prepared


def _residual(stats: ResidualStats) -> str:
    def metres(value: float | None) -> str:
        return "n/a" if value is None else f"{value:.3f} m"

    return f"median {metres(stats.median)}, p90 {metres(stats.p90)}, n {stats.n}"


def _print_alignment(result: AlignResult, world: World) -> None:
    """What --refine found, against what the world injected, and the residuals."""
    from sdprep.frames.similarity import Similarity

    record = result.record
    found = record.refinement
    injected = Similarity.from_dict(world.truth["refinement_true"])
    if record.refine.requested:
        verdict = "accepted" if record.refine.accepted else "REJECTED"
        _echo(f"refinement {verdict}: {record.refine.reason}")
    _echo(
        f"found    dx {found.dx_m:+.3f} m, dy {found.dy_m:+.3f} m, yaw {found.yaw_deg:+.4f} deg, "
        f"scale {found.scale:.6f}"
    )
    _echo(
        f"injected dx {injected.dx_m:+.3f} m, dy {injected.dy_m:+.3f} m, yaw {injected.yaw_deg:+.4f} deg; "
        f"recovered to {abs(found.dx_m - injected.dx_m):.3f} / {abs(found.dy_m - injected.dy_m):.3f} m, "
        f"{abs(found.yaw_deg - injected.yaw_deg):.4f} deg"
    )
    _echo(f"residual before: {_residual(record.residual_before_m)}")
    _echo(f"residual after : {_residual(record.residual_after_m)}")
    for warning in record.warnings:
        _echo(f"WARNING: {warning}")


def _verify(cfg: DemoConfig, prepared: PreparedStores) -> None:
    """[4/5]: sdprep verify on the first store."""
    from sdprep.verify import verify_store

    split = DEMO_SPLITS[0]
    click.echo(f"[4/5] sdprep verify on the {split} store ...")
    report = verify_store(prepared.stores[split], cfg.verify_dir, samples=cfg.verify_samples)
    failed = [c for c in report.checks if not c.passed]
    _echo(f"{len(report.checks) - len(failed)} of {len(report.checks)} checks passed")
    for check in failed:
        _echo(check.line())


def _train(cfg: DemoConfig, prepared: PreparedStores) -> Path:
    """[5/5]: the short training on the first store, evaluated on the second; the run folder."""
    from sdprep.bev.metrics import format_table

    train_split, val_split = DEMO_SPLITS
    run = cfg.train_config(prepared.stores[train_split])
    click.echo(
        f"[5/5] sdprep train --model {run.variant} --width {run.width} (about {run.max_minutes:g} min of "
        f"CPU) and evaluate on {val_split} ..."
    )
    evaluation = train_and_evaluate(run, prepared.stores[val_split], log=_echo)
    for line in format_table(evaluation["iou"]).splitlines():
        _echo(line)
    return run.out


def _print_written(cfg: DemoConfig, world: World, prepared: PreparedStores, train_dir: Path) -> None:
    """Where everything is."""
    truth = world.truth
    click.echo("")
    click.echo("Written:")
    click.echo(f"  nuScenes dataroot   {world.dataroot}  (version {truth['version']}, map {world.city})")
    for path in world.osm_paths:
        click.echo(f"  OSM extract         {path}")
    click.echo(
        f"  truth               {world.root / WORLD_FILE}  (injected misalignment, k = "
        f"{truth['projection']['scale']:.5f})"
    )
    click.echo(f"  alignment record    {prepared.alignment.record_path}")
    click.echo(f"  road skeleton       {prepared.alignment.skeleton_path}")
    for split, path in prepared.stores.items():
        click.echo(f"  store {split:<13} {path}")
    click.echo(f"  verify report       {cfg.verify_dir / 'verify.json'} (+ PNGs beside it)")
    click.echo(f"  verify page         {cfg.verify_dir / 'index.html'} (open it in a browser)")
    click.echo(f"  checkpoint, tables  {train_dir / 'checkpoint.pt'}, {train_dir / 'evaluate.json'}")
