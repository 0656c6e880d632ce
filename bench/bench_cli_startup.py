"""Warm start-up of ``sdprep --help`` and of each ``sdprep CMD --help``, for one or two source trees.

Each run is a fresh interpreter running the click group as the console script does, with the tree on
PYTHONPATH (run it from outside the trees, so the current folder does not shadow them); best of
``--repeats``, wall seconds and CPU seconds (user + sys of the child), the trees interleaved. A
second tree compares a change with what it started from, e.g. ``git archive main sdprep cli | tar -x
-C /tmp/before && ln -s cli /tmp/before/sdprep_cli``, then ``python bench/bench_cli_startup.py
/tmp/before .``. The commands are those of ``sdprep_cli.main.COMMANDS`` of the last tree.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

CODE = "import sys; from sdprep_cli.main import cli; cli(sys.argv[1:], prog_name='sdprep')"


def once(tree: Path, args: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one ``sdprep ARGS --help`` from ``tree``."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r0, t = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-c", CODE, *args, "--help"], env=env, capture_output=True, text=True
    )
    wall, r1 = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN)
    if run.returncode != 0:
        raise SystemExit(f"sdprep {' '.join(args)} --help failed from {tree}: {run.stderr[-500:]}")
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def commands(tree: Path) -> list[str]:
    """The command names the tree's lazy group lists."""
    code = "from sdprep_cli.main import COMMANDS; print(' '.join(COMMANDS))"
    env = dict(os.environ, PYTHONPATH=str(tree))
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()


def main() -> None:
    """CLI: the table of best wall and CPU seconds per command and tree."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="+", type=Path, help="source trees (holding sdprep/ and sdprep_cli/)")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    trees = [t.resolve() for t in a.trees]
    runs = [[], *([name] for name in commands(trees[-1]))]
    best: dict[tuple[Path, str], tuple[float, float]] = {}
    for _ in range(a.repeats):
        for args in runs:
            for tree in trees:
                wall, cpu = once(tree, args)
                key = (tree, " ".join(args) or "(group)")
                w0, c0 = best.get(key, (float("inf"), float("inf")))
                best[key] = (min(w0, wall), min(c0, cpu))
    print(
        f"{'sdprep ... --help':<18}"
        + "".join(f"{'wall / cpu s':>16}" for _ in trees)
        + "   "
        + " | ".join(map(str, trees))
    )
    for args in runs:
        name = " ".join(args) or "(group)"
        print(
            f"{name:<18}" + "".join(f"{best[(t, name)][0]:>8.3f} /{best[(t, name)][1]:>6.3f}" for t in trees)
        )
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
