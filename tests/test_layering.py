"""The floors of docs/index.md hold in the code: no import climbs a floor, no two modules import each other.

Read from the source (ast), so an import hidden in a function or under ``TYPE_CHECKING`` counts as
much as one at the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SDPREP = Path(__file__).resolve().parents[1] / "sdprep"

# docs/index.md, "The floors", from the ground up: a part imports parts of lower floors only.
FLOORS: list[set[str]] = [
    {"sdprep", "sdprep.errors", "sdprep.atomic", "sdprep.core"},
    {"sdprep.schema", "sdprep.frames", "sdprep.osm"},
    {"sdprep.records", "sdprep.datasets"},
    {"sdprep.align", "sdprep.store", "sdprep.splits", "sdprep.vectors"},
    {"sdprep.raster"},
    {"sdprep.sdprior"},
    {"sdprep.bev", "sdprep.export"},
    {"sdprep.verify"},
    {"sdprep.pipeline"},
    {"sdprep.synthetic"},
]
# Imports of sdprep inside functions: each defers something heavy on purpose, and says why.
MAX_DEFERRED = 3


def module_of(path: Path) -> str:
    rel = path.relative_to(SDPREP.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def part_of(module: str) -> str:
    """The part (a folder of sdprep, or a module beside them) a module belongs to."""
    names = module.split(".")
    return ".".join(names[:2])


def floor_of(part: str) -> int:
    for i, parts in enumerate(FLOORS):
        if part in parts:
            return i
    raise AssertionError(f"{part} is on no floor of FLOORS: add it to docs/index.md and this table")


def imports(path: Path) -> list[tuple[str, int, bool]]:
    """(module imported, line, inside a function) for every sdprep import of ``path``."""
    out: list[tuple[str, int, bool]] = []

    def visit(node: ast.AST, inside: bool) -> None:
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, ast.ImportFrom) and ch.level == 0 and ch.module:
                if ch.module.split(".")[0] == "sdprep":
                    # `from sdprep.x import y` may name the module sdprep.x.y
                    out.append((ch.module, ch.lineno, inside))
            elif isinstance(ch, ast.Import):
                out.extend((a.name, ch.lineno, inside) for a in ch.names if a.name.split(".")[0] == "sdprep")
            visit(ch, inside or isinstance(ch, (ast.FunctionDef, ast.AsyncFunctionDef)))

    visit(ast.parse(path.read_text()), False)
    return out


SOURCES = sorted(SDPREP.rglob("*.py"))


def test_every_part_is_on_a_floor() -> None:
    assert SOURCES, "no sources found"
    for path in SOURCES:
        floor_of(part_of(module_of(path)))


def test_no_import_climbs_a_floor_or_crosses_one() -> None:
    bad = []
    for path in SOURCES:
        here = part_of(module_of(path))
        for target, line, _ in imports(path):
            there = part_of(target)
            if there == "sdprep" and target == "sdprep":
                continue  # sdprep.__version__
            if there != here and floor_of(there) >= floor_of(here):
                bad.append(f"{path.relative_to(SDPREP.parent)}:{line} {here} -> {there}")
    assert not bad, "imports that climb or cross a floor:\n" + "\n".join(bad)


def test_no_two_modules_import_each_other() -> None:
    modules = {module_of(p): p for p in SOURCES}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for m, path in modules.items():
        for target, _, _ in imports(path):
            if target in modules and target != m:
                graph[m].add(target)
    # a cycle through package faces (a package's __init__ importing its own modules) is no cycle
    faces = {m for m, p in modules.items() if p.name == "__init__.py"}
    seen: dict[str, int] = {}
    stack: list[str] = []

    def walk(m: str) -> list[str] | None:
        seen[m] = 1
        stack.append(m)
        for t in sorted(graph[m] - faces):
            if seen.get(t) == 1:
                return stack[stack.index(t) :] + [t]
            if t not in seen and (cycle := walk(t)):
                return cycle
        seen[m] = 2
        stack.pop()
        return None

    for m in sorted(graph):
        if m not in seen and m not in faces:
            cycle = walk(m)
            assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_sdprep_imports_sit_at_the_top_except_a_few_deferred_ones_that_say_why() -> None:
    deferred = []
    for path in SOURCES:
        lines = path.read_text().splitlines()
        for target, line, inside in imports(path):
            if inside:
                above = lines[line - 2].strip()
                comment = "\n".join(ln.strip() for ln in lines[max(0, line - 4) : line - 1])
                assert above.startswith("#") and "deferred:" in comment, (
                    f"{path.relative_to(SDPREP.parent)}:{line} imports {target} inside a function "
                    "without a '# deferred: why' comment above it"
                )
                deferred.append(f"{path.relative_to(SDPREP.parent)}:{line}")
    assert len(deferred) <= MAX_DEFERRED, f"{len(deferred)} deferred sdprep imports: {deferred}"


CORE = ["sdprep.core.samples", "sdprep.core.layers", "sdprep.core.surface", "sdprep.core.arrays"]


@pytest.mark.parametrize("name", CORE)
def test_the_core_imports_nothing_of_the_stages(name: str) -> None:
    path = SDPREP.parent / (name.replace(".", "/") + ".py")
    assert {part_of(t) for t, _, _ in imports(path)} <= FLOORS[0]
