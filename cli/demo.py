"""``sdprep demo``: build a small synthetic world and run every pipeline stage that exists."""

from __future__ import annotations

import time
from pathlib import Path

import click
from sdprep_cli.options import city_option, handle_errors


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
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the synthetic world.")
@click.option(
    "--scenes",
    type=click.IntRange(2, 10),
    default=10,
    show_default=True,
    help="Scenes in the v1.0-mini world (12 keyframes each).",
)
@click.option(
    "--offset",
    nargs=2,
    type=float,
    default=(4.0, -3.0),
    show_default=True,
    metavar="DX DY",
    help="Misalignment injected into the OSM extract, metres (what `align --refine` must recover).",
)
@click.option(
    "--rotation",
    type=float,
    default=0.3,
    show_default=True,
    metavar="DEG",
    help="Rotation injected into the OSM extract, degrees.",
)
@click.option(
    "--train-minutes",
    type=float,
    default=1.0,
    show_default=True,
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
    from sdprep.frames import nuscenes_city
    from sdprep.synthetic import Misalignment, WorldConfig, build_world
    from sdprep.synthetic.world import WORLD_FILE

    city_rec = nuscenes_city(city)
    if out_dir.exists() and any(out_dir.iterdir()) and not (out_dir / "world" / WORLD_FILE).exists():
        raise click.UsageError(f"{out_dir} holds files that are not an sdprep demo: choose another --out")
    t0 = time.perf_counter()
    cfg = WorldConfig(
        city=city_rec.name,
        seed=seed,
        n_scenes=scenes,
        misalignment=Misalignment(offset[0], offset[1], rotation, 1.0),
    )
    click.echo(
        f"[1/5] building a synthetic {city_rec.name} world ({scenes} scenes) in {out_dir / 'world'} ..."
    )
    world = build_world(cfg, out_dir / "world", overwrite=True, progress=True)
    truth = world.truth
    click.echo(
        f"      {truth['n_samples']} keyframes, {truth['osm_counts']['ways']} OSM ways "
        f"({truth['osm_counts']['road_ways']} roads) in {time.perf_counter() - t0:.1f} s"
    )
    from sdprep.align import AlignConfig, align_city

    click.echo(f"[2/5] sdprep align --refine: OSM extract -> {city_rec.name} map frame ...")
    result = align_city(
        AlignConfig(
            dataset="nuscenes",
            city=city_rec.name,
            dataroot=world.dataroot,
            osm=world.osm_paths[-1],
            out=out_dir / "align",
            refine=True,
        )
    )
    ref, true = result.record["refinement"], truth["refinement_true"]
    for line in result.summary_lines()[-5:-1]:
        click.echo("      " + line)
    click.echo(
        f"      injected dx {true['dx_m']:+.3f} m, dy {true['dy_m']:+.3f} m, yaw {true['yaw_deg']:+.4f} deg; "
        f"recovered to {abs(ref['dx_m'] - true['dx_m']):.3f} / {abs(ref['dy_m'] - true['dy_m']):.3f} m, "
        f"{abs(ref['yaw_deg'] - true['yaw_deg']):.4f} deg"
    )
    from sdprep.raster.job import RasterConfig, rasterize

    click.echo("[3/5] sdprep rasterize: SD tiles + GT masks of mini_train and mini_val -> zarr stores ...")
    stores = {}
    for split in ("mini_train", "mini_val"):
        stores[split] = out_dir / f"{split}.zarr"
        if stores[split].exists():
            import shutil

            shutil.rmtree(stores[split])
        summary = rasterize(
            RasterConfig(
                dataset="nuscenes",
                dataroot=world.dataroot,
                align_dir=out_dir / "align",
                store=stores[split],
                split=split,
                workers=2,
            )
        )
        click.echo(f"      {split}: " + "; ".join(summary.lines()[:2]))
    from sdprep.verify import verify_store

    click.echo("[4/5] sdprep verify on the mini_train store ...")
    report = verify_store(stores["mini_train"], out_dir / "verify", samples=4)
    failed = [c for c in report.checks if not c.passed]
    click.echo(
        f"      {len(report.checks) - len(failed)} of {len(report.checks)} checks passed"
        + "".join(f"\n      {c.line()}" for c in failed)
    )
    from sdprep.bev.metrics import format_table
    from sdprep.bev.train import TrainConfig, evaluate, train

    click.echo(
        f"[5/5] sdprep train --model concat --width 16 (about {train_minutes:g} min of CPU) and evaluate"
        " on mini_val ..."
    )
    run_dir = out_dir / "train"
    if run_dir.exists():
        import shutil

        shutil.rmtree(run_dir)
    train(
        TrainConfig(
            store=stores["mini_train"],
            out=run_dir,
            variant="concat",
            epochs=50,
            batch_size=4,
            lr=2e-3,
            width=16,
            workers=0,
            max_minutes=train_minutes,
        ),
        log=lambda line: click.echo("      " + line),
    )
    evaluation = evaluate(stores["mini_val"], run_dir / "checkpoint.pt", run_dir / "evaluate.json")
    for line in format_table(evaluation["iou"]).splitlines():
        click.echo("      " + line)
    click.echo("")
    click.echo("Written:")
    click.echo(f"  nuScenes dataroot   {world.dataroot}  (version {truth['version']}, map {truth['city']})")
    for p in world.osm_paths:
        click.echo(f"  OSM extract         {p}")
    click.echo(
        f"  truth               {world.root / WORLD_FILE}  (injected misalignment, k = "
        f"{truth['projection']['scale']:.5f})"
    )
    click.echo(f"  alignment record    {result.record_path}")
    click.echo(f"  road skeleton       {result.skeleton_path}")
    for split, path in stores.items():
        click.echo(f"  store {split:<13} {path}")
    click.echo(f"  verify report       {out_dir / 'verify' / 'verify.json'} (+ PNGs beside it)")
    click.echo(f"  checkpoint, tables  {run_dir / 'checkpoint.pt'}, {run_dir / 'evaluate.json'}")
