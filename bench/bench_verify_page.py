"""What verify's page (index.html) costs and weighs on a 1,000-sample store.

Builds a generated nuScenes world of 10 scenes x 125 keyframes (64 px cameras), rasterizes its
mini_train split (1,000 samples), runs ``verify --samples N``, then measures writing the page
(its thumbnails included), the page's bytes and what it loads (the pictures it shows), and the
page's bytes were all 1,000 samples drawn (the drawn-sample records replicated, as
tests/verify/test_report.py does).

    python bench/bench_verify_page.py [--work DIR] [--samples 64]
    python bench/bench_verify_page.py --verified DIR   # the page part only, on a verify folder
"""

from __future__ import annotations

import argparse
import copy
import json
import re
import tempfile
import time
from pathlib import Path
from typing import Any

from sdprep.synthetic import WorldConfig, build_world
from sdprep.synthetic.demo import DEMO_MISALIGNMENT
from sdprep.synthetic.prepare import prepare_world
from sdprep.verify import verify_store
from sdprep.verify.report import PAGE_NAME, render_page, write_page

WORLD = WorldConfig(misalignment=DEMO_MISALIGNMENT, n_scenes=10, keyframes_per_scene=125, image_width_px=64)


def page_figures(folder: Path) -> dict[str, Any]:
    """Writing the page of ``folder/verify.json`` (best of 3) and what it weighs."""
    doc = json.loads((folder / "verify.json").read_text())
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        write_page(folder, doc)
        times.append(time.perf_counter() - t0)
    page = (folder / PAGE_NAME).read_bytes()
    shown = set(re.findall(rb'<img src="([^"]+)"', page))
    pictures = sum((folder / s.decode()).stat().st_size for s in shown)
    drawn = [s for s in doc["samples"] if any(f.startswith("samples/") for f in s["figures"])]
    every = copy.deepcopy(doc)
    every["samples"] = []
    for i in range(doc["integrity"]["n_samples"]):
        s = copy.deepcopy(drawn[0])
        s.update(index=i, sample_token=f"{i:032x}", figures=[f"samples/sample_{i:06d}.png"])
        every["samples"].append(s)
    every["figures"] = [*doc["figures"], *(s["figures"][0] for s in every["samples"])]
    return {
        "store_samples": doc["integrity"]["n_samples"],
        "drawn_samples": len(drawn),
        "write_page_s": round(min(times), 3),
        "page_bytes": len(page),
        "pictures_shown": len(shown),
        "pictures_bytes": pictures,
        "page_and_pictures_bytes": len(page) + pictures,
        "page_bytes_every_sample_drawn": len(render_page(every).encode()),
    }


def main() -> None:
    """Build, verify and measure (or measure the page of --verified only); print the figures as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, help="where the world, store and verify folder go")
    parser.add_argument("--samples", type=int, default=64, help="verify --samples")
    parser.add_argument("--verified", type=Path, help="measure the page of this verify folder only")
    args = parser.parse_args()
    if args.verified is not None:
        print(json.dumps(page_figures(args.verified), indent=2))
        return
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        world = build_world(WORLD, work / "world", overwrite=True)
        store = prepare_world(world, work, ["mini_train"]).stores["mini_train"]
        t0 = time.perf_counter()
        verify_store(store, work / "verify", samples=args.samples)
        result = {"verify_s": round(time.perf_counter() - t0, 1), **page_figures(work / "verify")}
        print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
