"""``sdprep demo`` as library calls: its configuration, and the short training and evaluation at the end.

The demo builds a world (:mod:`sdprep.synthetic.world`), aligns and rasterizes it
(:func:`sdprep.synthetic.prepare.prepare_world`), verifies the first store, then trains and evaluates
(:func:`train_and_evaluate`) (docs/contract.md section 5); the command (``sdprep_cli.demo``) only prints.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from sdprep.bev.config import TrainConfig
from sdprep.datasets import get_adapter
from sdprep.errors import ConfigError, InputFileError
from sdprep.synthetic.world import WORLD_FILE, Misalignment, WorldConfig

# The splits of a v1.0-mini world (8 + 2 scene names), as the devkit's mini split defines them.
DEMO_SPLITS: Final[tuple[str, str]] = ("mini_train", "mini_val")
# What the demo injects into its OSM extract (and ``align --refine`` must recover): 4 / -3 m, 0.3 deg.
DEMO_MISALIGNMENT: Final[Misalignment] = Misalignment(4.0, -3.0, 0.3, 1.0)


@dataclass(frozen=True)
class DemoConfig:
    """One ``sdprep demo`` run: the world to build in ``out/world``, and the short training at the end.

    The demo aligns with ``--refine``, rasterizes :data:`DEMO_SPLITS` into ``out/<split>.zarr`` with
    ``raster_workers`` processes, verifies the first store (``verify_samples`` sample figures) and trains
    BLOS-BEV (concat, width 16) for ``train_minutes`` of CPU on it (:meth:`train_config`).
    """

    out: Path
    world: WorldConfig = field(default_factory=lambda: WorldConfig(misalignment=DEMO_MISALIGNMENT))
    train_minutes: float = 1.0
    raster_workers: int = 2
    verify_samples: int = 4

    def __post_init__(self) -> None:
        if not self.train_minutes > 0:
            raise ConfigError(f"train_minutes (--train-minutes) must be > 0, got {self.train_minutes}")
        if self.raster_workers < 1:
            raise ConfigError(f"raster_workers must be >= 1, got {self.raster_workers}")
        if self.verify_samples < 1:
            raise ConfigError(f"verify_samples must be >= 1, got {self.verify_samples}")

    @property
    def city_name(self) -> str:
        """The world's city by its canonical name (``boston`` -> ``boston-seaport``)."""
        return get_adapter(self.world.dataset).city(self.world.city).name

    @property
    def world_dir(self) -> Path:
        """Where the world is built: ``out/world``."""
        return self.out / "world"

    @property
    def verify_dir(self) -> Path:
        """Where ``sdprep verify`` of the first store writes: ``out/verify``."""
        return self.out / "verify"

    def check_out(self) -> None:
        """Refuse an ``out`` that holds files but no demo, so that rebuilding it never deletes them."""
        if self.out.exists() and any(self.out.iterdir()) and not (self.world_dir / WORLD_FILE).exists():
            raise InputFileError(
                f"{self.out} holds files that are not an sdprep demo: choose another --out (an empty "
                "or new folder, or an earlier demo's)"
            )

    def train_config(self, store: Path) -> TrainConfig:
        """The demo's short CPU run on ``store``, into ``out/train``, stopped after ``train_minutes``."""
        return TrainConfig.from_recipe(
            "cpu-miniature",
            store,
            self.out / "train",
            variant="concat",
            epochs=50,
            batch_size=4,
            workers=0,
            max_minutes=self.train_minutes,
        )


def train_and_evaluate(run: TrainConfig, val_store: Path, log: Callable[[str], None]) -> dict[str, Any]:
    """Train ``run`` from scratch (its ``out`` folder replaced), then evaluate it on ``val_store``.

    Returns :func:`sdprep.bev.train.evaluate`'s result, also written to ``run.out/evaluate.json``.
    """
    # deferred: sdprep.bev.train needs torch, an optional extra (sdprep[torch]); `sdprep --help` imports
    # this module (cli/demo.py) and must not load it
    from sdprep.bev.train import evaluate, train

    if run.out.exists():
        shutil.rmtree(run.out)
    train(run, log=log)
    return evaluate(val_store, run.out / "checkpoint.pt", run.out / "evaluate.json")


__all__ = ["DEMO_MISALIGNMENT", "DEMO_SPLITS", "DemoConfig", "train_and_evaluate"]
