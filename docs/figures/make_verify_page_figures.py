"""Makes docs/figures/verify_page_pass.png and verify_page_fail.png: `sdprep verify`'s page in Chromium.

Two stores of the world `sdprep demo` builds (its configuration, its 4 / -3 m, 0.3 deg injected
error): aligned with --refine and rasterized (verify passes), and the same with the aligned skeleton
moved 8 m east before rasterizing (verify fails). Each is verified and its `index.html` is
screenshotted by headless Chromium (Debian's `chromium`; `apt-get install chromium`).

    python docs/figures/make_verify_page_figures.py [--work DIR]

`--work DIR` keeps the world and the stores there (a second run reuses the world). The browser
helpers (:func:`chromium`, :func:`screenshot`, :func:`dump_dom`) are shared with
tests/verify/test_report_browser.py.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

from sdprep.pipeline import rasterize_splits
from sdprep.synthetic import World, WorldConfig, build_world
from sdprep.synthetic.demo import DemoConfig
from sdprep.synthetic.prepare import prepare_world, world_align_config
from sdprep.synthetic.world import WORLD_FILE
from sdprep.verify import verify_store

HERE = Path(__file__).parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(ROOT / "tests" / "verify"))
from real_shifts import shifted  # type: ignore[import-not-found]  # noqa: E402  (the tests' skeleton move)

#: How far the failing store's aligned skeleton is moved (map frame, metres).
MOVE_M = (8.0, 0.0)
# Headless, no sandbox (CI runs as root), no GPU; a fixed window so screenshots are comparable.
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run")


def chromium() -> str | None:
    """The Chromium executable on PATH (Debian: ``chromium``), None where there is none."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _run(args: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    exe = chromium()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (Debian / Ubuntu: apt-get install chromium)")
    with tempfile.TemporaryDirectory() as profile:  # a fresh profile: no state between runs
        return subprocess.run(
            [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=True,
            env={**os.environ, "HOME": profile},
        )


def screenshot(page: Path, png: Path, width: int = 1280, height: int = 2000, timeout_s: float = 120) -> Path:
    """A ``width`` x ``height`` screenshot of the top of ``page`` (a local HTML file)."""
    _run([f"--window-size={width},{height}", f"--screenshot={png}", page.resolve().as_uri()], timeout_s)
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot {png}")
    return png


def dump_dom(page: Path, timeout_s: float = 120) -> str:
    """The DOM of ``page`` after its load event (its scripts have run), as HTML."""
    return _run(["--dump-dom", page.resolve().as_uri()], timeout_s).stdout


def demo_world(work: Path, config: WorldConfig | None = None) -> World:
    """The world ``sdprep demo`` builds (``config``: another), in ``work/world``, reused when there."""
    cfg = config or DemoConfig(out=work).world
    if (work / "world" / WORLD_FILE).is_file():
        return World.load(work / "world")
    return build_world(cfg, work / "world", overwrite=True)


def passing_and_failing(world: World, work: Path, samples: int = 4, **raster: Any) -> tuple[Path, Path]:
    """The verify folders of the aligned store (passes) and of the one moved :data:`MOVE_M` (fails).

    ``raster``: further :class:`sdprep.raster.RasterConfig` fields for both stores.
    """
    prepared = prepare_world(world, work / "aligned", ["mini_train"], **raster)
    good = verify_store(prepared.stores["mini_train"], work / "verify-pass", samples=samples)
    align = world_align_config(world, work / "aligned")
    moved = replace(align, out=shifted(prepared.align_dir, work / "moved-align", *MOVE_M))
    version = world.truth.get("version")
    stores = rasterize_splits(
        moved, ["mini_train"], work / "moved", version=version, overwrite=True, **raster
    )
    bad = verify_store(stores["mini_train"].store, work / "verify-fail", samples=samples)
    if not good.passed or bad.passed:
        raise RuntimeError(
            f"the aligned store should pass ({good.passed}) and the moved one fail ({bad.passed})"
        )
    return work / "verify-pass", work / "verify-fail"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--work", type=Path, help="keep the world and stores here (default: a temporary folder)"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        for name in ("aligned", "moved-align", "moved", "verify-pass", "verify-fail"):
            shutil.rmtree(work / name, ignore_errors=True)
        passing, failing = passing_and_failing(demo_world(work), work)
        for folder, name in ((passing, "verify_page_pass.png"), (failing, "verify_page_fail.png")):
            print(screenshot(folder / "index.html", HERE / name))


if __name__ == "__main__":
    main()
