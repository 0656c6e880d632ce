"""Makes docs/figures/verify_sample.png, verify_overview.png and verify_contact_sheet.png (`sdprep verify`).

The store: a generated Boston world whose OSM extract carries an injected 8 m / 0.4 deg error, aligned
with --refine and rasterized (sdprep.synthetic.prepare.prepare_world).
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from sdprep.synthetic import Misalignment, WorldConfig, build_world
from sdprep.synthetic.prepare import prepare_world
from sdprep.verify import verify_store

HERE = Path(__file__).parent


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        world = build_world(
            WorldConfig(
                seed=12,
                n_scenes=4,
                keyframes_per_scene=8,
                image_width_px=64,
                misalignment=Misalignment(8.0, 0.0, 0.4),
            ),
            t / "w",
        )
        store = prepare_world(world, t / "p", ["mini_train"]).stores["mini_train"]
        report = verify_store(store, t / "v", samples=4)
        sample = next(p for p in report.figures if p.parent.name == "samples")
        shutil.copy(sample, HERE / "verify_sample.png")
        shutil.copy(t / "v" / "overview_boston-seaport.png", HERE / "verify_overview.png")
        shutil.copy(t / "v" / "contact_sheet.png", HERE / "verify_contact_sheet.png")
    print(HERE / "verify_sample.png", HERE / "verify_overview.png", HERE / "verify_contact_sheet.png")


if __name__ == "__main__":
    main()
