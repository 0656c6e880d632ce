"""The SD corruption suite's names, magnitudes and the parsed ``--sd-corruption`` SPEC.

SPEC is ``NAME:LEVEL[,NAME:LEVEL...][,seed=N][,mix]`` (docs/contract.md section 5): LEVEL a number
in [0, 3] (0 is the identity; 1, 2 and 3 are the severities of :data:`CORRUPTIONS`, a fractional level
interpolates linearly between them), ``seed=N`` the seed of every draw, ``mix`` one member per sample
at a level drawn uniformly in [0, LEVEL] (training augmentation, M3TR-style) instead of every member
applied. ``suite:LEVEL`` stands for every NAME at LEVEL. The members always apply in the order of
:data:`CORRUPTIONS` (map content, then geometry, then the prior's coverage, then the ego pose),
whatever the order of the text. docs/model.md, "SD corruptions".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Final, Literal

from sdprep.errors import ConfigError

if TYPE_CHECKING:  # numpy loads on first use: ``--help`` lists the suite without it
    import numpy as np
    from numpy.typing import NDArray

Scope = Literal["city", "sample"]


@dataclass(frozen=True)
class Member:
    """One corruption of the suite: its magnitude at severities 1, 2, 3 and what it is per level.

    ``scope``: ``city`` when its draws are keyed by (seed, city, osm_id) or a map-frame field of the
    city, so that every sample that sees a way sees it corrupted the same way (a stale or wrong map);
    ``sample`` when they are keyed by the sample token (what differs from one drive to the next).
    """

    name: str
    severities: tuple[float, float, float]
    unit: str
    what: str
    scope: Scope

    def magnitude(self, level: float) -> float:
        """The magnitude at ``level`` in [0, 3]: 0 at 0, linear between the severities."""
        import numpy as np

        return float(self.magnitudes(np.array([float(level)]))[0])

    def magnitudes(self, levels: NDArray[np.float64]) -> NDArray[np.float64]:
        """The magnitude at each of ``levels`` (L,) (in [0, 3]): 0 at 0, linear between the severities."""
        import numpy as np

        return level_magnitudes(np.broadcast_to(self.anchors, (len(levels), 4)), levels)

    @property
    def anchors(self) -> tuple[float, float, float, float]:
        """The magnitudes at levels 0, 1, 2, 3."""
        return (0.0, *self.severities)

    def describe(self) -> str:
        """``name: what 1/2/3 unit`` for ``--help``."""
        levels = "/".join(f"{v:g}" for v in self.severities)
        return f"{self.name}: {self.what} {levels}{self.unit} ({self.scope})"


def level_magnitudes(anchors: NDArray[np.float64], levels: NDArray[np.float64]) -> NDArray[np.float64]:
    """(L,) the magnitude at each of ``levels`` (in [0, 3]), level k's member's anchors ``anchors[k]``.

    ``anchors`` (L, 4): :attr:`Member.anchors` per level (in ``mix`` each sample its own member);
    linear between them.
    """
    import numpy as np

    lo = np.minimum(np.floor(levels).astype(np.int64), 2)
    rows = np.arange(len(levels))
    base = anchors[rows, lo]
    out: NDArray[np.float64] = base + (levels - lo) * (anchors[rows, lo + 1] - base)
    return out


#: The suite, in the order its members apply. Magnitudes: docs/model.md, "SD corruptions".
CORRUPTIONS: Final[tuple[Member, ...]] = (
    Member("outdated", (0.1, 0.2, 0.3), "", "deleted and phantom ways (copies 20-60 m off), share", "city"),
    Member("delete", (0.1, 0.3, 0.5), "", "ways deleted (uniform over ways), share", "city"),
    Member("reclass", (0.1, 0.3, 0.5), "", "ways given the next class up or down, share", "city"),
    Member("offset", (1.0, 3.0, 5.0), " m", "per-way lateral offset, sigma", "city"),
    Member("warp", (2.0, 5.0, 10.0), " m", "smooth warp field (100 m scale), RMS", "city"),
    Member("simplify", (2.0, 5.0, 10.0), " m", "Douglas-Peucker simplification, tolerance", "sample"),
    Member("mask", (0.2, 0.45, 0.7), "", "P-MapNet patches (grid 25/20/10/8) masked, ratio", "sample"),
    Member("pose", (2.0, 5.0, 10.0), "", "ego shift <= m and yaw <= deg (the SD noise)", "sample"),
)
NAMES: Final[tuple[str, ...]] = tuple(m.name for m in CORRUPTIONS)
BY_NAME: Final[dict[str, Member]] = {m.name: m for m in CORRUPTIONS}
#: The severities ``evaluate --robustness`` runs every member at.
SEVERITIES: Final[tuple[int, ...]] = (1, 2, 3)
MAX_LEVEL: Final[float] = 3.0
#: Shorthand of SPEC for every member at one level.
SUITE: Final[str] = "suite"
_ONE_OF: Final[str] = ", ".join(NAMES)


@dataclass(frozen=True)
class CorruptionSpec:
    """A parsed SPEC: ``levels`` (name, level) in the order of :data:`CORRUPTIONS`, a seed, the mode.

    ``mix`` False: every member applies at its level; True: one member per (sample, epoch), drawn
    uniformly among ``levels``, at a level drawn uniformly in [0, its LEVEL].
    """

    levels: tuple[tuple[str, float], ...] = ()
    seed: int = 0
    mix: bool = False

    def __post_init__(self) -> None:
        names = [n for n, _ in self.levels]
        for name, level in self.levels:
            if name not in BY_NAME:
                raise ConfigError(
                    f"--sd-corruption: unknown corruption {name!r}; use one of {', '.join(NAMES)}"
                )
            if not (isinstance(level, int | float) and 0.0 <= level <= MAX_LEVEL):
                raise ConfigError(
                    f"--sd-corruption {name}:{level}: LEVEL must be a number in [0, {MAX_LEVEL:g}] (0: none)"
                )
        if len(set(names)) != len(names):
            twice = sorted({n for n in names if names.count(n) > 1})
            raise ConfigError(f"--sd-corruption names {', '.join(twice)} more than once: give each once")
        if names != [n for n in NAMES if n in names]:
            raise ConfigError(f"CorruptionSpec.levels must follow the suite's order {NAMES}, got {names}")

    @property
    def is_identity(self) -> bool:
        """Whether no member changes anything (no member, or every level 0)."""
        return all(level == 0 for _, level in self.levels)

    def level(self, name: str) -> float:
        """The level of ``name`` (0 when it is not in the spec)."""
        return dict(self.levels).get(name, 0.0)

    def with_seed(self, seed: int) -> CorruptionSpec:
        """The same spec with another seed."""
        return CorruptionSpec(self.levels, seed, self.mix)

    def to_text(self) -> str:
        """The canonical SPEC text (parses back to this spec)."""
        parts = [f"{n}:{lv:g}" for n, lv in self.levels] + [f"seed={self.seed}"]
        return ",".join(parts + (["mix"] if self.mix else []))

    def __str__(self) -> str:
        return self.to_text()


def parse_corruption_spec(text: str, seed: int | None = None) -> CorruptionSpec:
    """The :class:`CorruptionSpec` of SPEC ``text``; ``seed`` is used where the text has no ``seed=``.

    Every error is one line naming the bad part: ``delte:1`` (unknown name), ``delete:4`` (level out
    of range), ``delete`` (no level), ``seed=x``.
    """
    levels: dict[str, float] = {}
    found_seed: int | None = None
    mix = False
    items = [p.strip() for p in str(text).split(",")]
    if not any(items):
        raise ConfigError(
            f"--sd-corruption {text!r} is empty: give NAME:LEVEL[,NAME:LEVEL...], NAME one of {_ONE_OF}"
        )
    for item in items:
        if not item:
            raise ConfigError(f"--sd-corruption {text!r}: an empty item between commas")
        if item == "mix":
            mix = True
            continue
        if item.startswith("seed="):
            try:
                found_seed = int(item[5:])
            except ValueError:
                raise ConfigError(f"--sd-corruption {text!r}: {item!r} is not seed=INTEGER") from None
            continue
        name, sep, value = item.partition(":")
        name = name.strip()
        if not sep:
            raise ConfigError(
                f"--sd-corruption {text!r}: {item!r} has no level; write NAME:LEVEL, e.g. {name}:1"
            )
        if name != SUITE and name not in BY_NAME:
            raise ConfigError(
                f"--sd-corruption {text!r}: unknown corruption {name!r}; use one of {_ONE_OF} or {SUITE}"
            )
        try:
            level = float(value)
        except ValueError:
            raise ConfigError(
                f"--sd-corruption {text!r}: level {value!r} of {name} is not a number in [0, 3]"
            ) from None
        if not 0.0 <= level <= MAX_LEVEL:
            raise ConfigError(
                f"--sd-corruption {text!r}: level {value} of {name} is outside [0, {MAX_LEVEL:g}]"
            )
        for member in NAMES if name == SUITE else (name,):
            if member in levels:
                raise ConfigError(f"--sd-corruption {text!r}: {member} is given more than once")
            levels[member] = level
    ordered = tuple((n, levels[n]) for n in NAMES if n in levels)
    if not ordered:
        raise ConfigError(
            f"--sd-corruption {text!r} names no corruption; use NAME:LEVEL with NAME one of {_ONE_OF}"
        )
    return CorruptionSpec(ordered, found_seed if found_seed is not None else (seed or 0), mix)


def help_text() -> str:
    """The corruptions and their levels, as ``--help`` lists them."""
    rows = "; ".join(m.describe() for m in CORRUPTIONS)
    return (
        f"SPEC = NAME:LEVEL[,NAME:LEVEL...][,seed=N][,mix], LEVEL in [0, 3] (0 none; fractional levels "
        f"interpolate), {SUITE}:LEVEL = every NAME. Severities 1/2/3: {rows}. mix: one member per sample "
        "at a level drawn in [0, LEVEL] (training). Needs a store with SD polylines."
    )


__all__ = [
    "BY_NAME",
    "CORRUPTIONS",
    "MAX_LEVEL",
    "NAMES",
    "SEVERITIES",
    "SUITE",
    "CorruptionSpec",
    "Member",
    "Scope",
    "help_text",
    "level_magnitudes",
    "parse_corruption_spec",
]
