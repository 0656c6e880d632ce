"""`sdprep export maptrv2` on the real Argoverse 2 logs of ../shared/data: per-frame GT time, file I/O.

python bench/bench_export.py [--stride N] [--workdir W]

Aligns the logs' real SD roads (no --refine: the SD prior's fit does not enter the timing), exports
every N-th pose (default 20), and prints: the per-frame time of the av2 GT vectors (one core), the
export's wall time per frame, the file's size, the portable writer's time against pickle's C writer
on the same document, and the safe reader's time against pickle.load.
"""

from __future__ import annotations

import argparse
import io
import pickle
import sys
import tempfile
import time
from pathlib import Path

from sdprep.datasets.maptr_infos import Av2Frames, av2_static_map
from sdprep.export.config import MaptrExportConfig
from sdprep.export.maptrv2 import export_maptrv2
from sdprep.export.safe_pickle import dumps, safe_load
from sdprep.vectors.av2 import Av2VectorMap

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the real dataroots the tests build
import real_roots  # type: ignore[import-not-found]  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    """Run the bench and print its lines."""
    p = argparse.ArgumentParser()
    p.add_argument("--stride", type=int, default=20)
    p.add_argument("--workdir", type=Path, default=None)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        if not (work / "align").is_dir():  # the logs linked as users lay them out, their SD aligned
            real_roots.av2_root(SHARED, work, split="val", refine=False)
        frames = Av2Frames(work / "dataroot", "val", a.stride)
        n, seconds = 0, 0.0
        for log in frames.logs():
            vmap = Av2VectorMap(av2_static_map(frames.archive(log)))
            for frame in frames.frames(log):
                t0 = time.perf_counter()
                vmap.vectors(frame.frame_R, frame.frame_t)
                seconds += time.perf_counter() - t0
                n += 1
        print(f"av2 GT vectors: {n} frames, {1000 * seconds / n:.1f} ms a frame (one core)")
        out = work / "av2_map_infos_val.pkl"
        t0 = time.perf_counter()
        summary = export_maptrv2(
            MaptrExportConfig(
                "av2", work / "dataroot", work / "align", out, split="val", frame_stride=a.stride
            )
        )
        wall = time.perf_counter() - t0
        print(
            f"export: {summary.n_infos} infos in {wall:.1f} s "
            f"({1000 * wall / summary.n_infos:.1f} ms a frame)"
        )
        data = out.read_bytes()
        doc = pickle.loads(data)
        print(f"file: {len(data) / 1e6:.2f} MB, {len(data) / summary.n_infos / 1e3:.1f} kB an info")
        t0 = time.perf_counter()
        dumps(doc)
        portable = time.perf_counter() - t0
        t0 = time.perf_counter()
        pickle.dumps(doc, protocol=4)
        c_writer = time.perf_counter() - t0
        print(f"write: portable {portable:.3f} s, pickle's C writer {c_writer:.3f} s")
        t0 = time.perf_counter()
        safe_load(io.BytesIO(data))
        safe = time.perf_counter() - t0
        t0 = time.perf_counter()
        pickle.loads(data)
        plain = time.perf_counter() - t0
        print(f"read: safe unpickler {safe:.3f} s, pickle.loads {plain:.3f} s")


if __name__ == "__main__":
    main()
