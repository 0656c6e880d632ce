"""Makes docs/figures/verify_sample.png, verify_overview.png, verify_contact_sheet.png and
verify_cameras_demo.png (`sdprep verify`).

The stores: generated Boston worlds whose OSM extract carries an injected error, aligned with
--refine and rasterized (sdprep.synthetic.prepare.prepare_world); the camera sheet's world renders
its images at 400 px.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from sdprep.synthetic import Misalignment, WorldConfig, build_world
from sdprep.synthetic.prepare import prepare_world
from sdprep.verify import verify_store
from sdprep.verify.run import VerifyReport

HERE = Path(__file__).parent


def _verify_world(cfg: WorldConfig, t: Path, samples: int) -> VerifyReport:
    """verify's report (pictures under ``t / "v"``) of the mini_train store of the world of ``cfg``."""
    world = build_world(cfg, t / "w")
    store = prepare_world(world, t / "p", ["mini_train"]).stores["mini_train"]
    return verify_store(store, t / "v", samples=samples)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        cfg = WorldConfig(
            seed=12,
            n_scenes=4,
            keyframes_per_scene=8,
            image_width_px=64,
            misalignment=Misalignment(8.0, 0.0, 0.4),
        )
        report = _verify_world(cfg, t, samples=4)
        sample = next(p for p in report.figures if p.parent.name == "samples")
        shutil.copy(sample, HERE / "verify_sample.png")
        shutil.copy(t / "v" / "overview_boston-seaport.png", HERE / "verify_overview.png")
        shutil.copy(t / "v" / "contact_sheet.png", HERE / "verify_contact_sheet.png")
    print(HERE / "verify_sample.png", HERE / "verify_overview.png", HERE / "verify_contact_sheet.png")
    with tempfile.TemporaryDirectory() as tmp:
        cfg = WorldConfig(
            seed=3,
            n_scenes=2,
            keyframes_per_scene=4,
            image_width_px=400,
            misalignment=Misalignment(6.0, -4.0, 0.4, 1.0),
        )
        report = _verify_world(cfg, Path(tmp), samples=1)
        sheet = next(p for p in report.figures if p.parent.name == "cameras")
        shutil.copy(sheet, HERE / "verify_cameras_demo.png")
    print(HERE / "verify_cameras_demo.png")


if __name__ == "__main__":
    main()
