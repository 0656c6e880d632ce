"""The keyed draws of the SD corruption suite: 64-bit hashes, never a global generator.

:func:`stable_key` hashes any parts to 64 bits the same way in every process (Python's ``hash`` is
salted); :func:`way_uniforms` turns (key, salt, way id) into uniforms with splitmix64's finaliser, a
whole batch of ways in one pass; :class:`BatchContext` holds what a batch's draws are keyed by (seed,
epoch, tokens, cities, poses). docs/model.md, "SD corruptions".
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from sdprep.frames.tile import TileSpec
from sdprep.sdprior.polylines import F64

_GOLDEN: Final = np.uint64(0x9E3779B97F4A7C15)
_M1: Final = np.uint64(0xBF58476D1CE4E5B9)
_M2: Final = np.uint64(0x94D049BB133111EB)


def stable_key(*parts: int | str) -> int:
    """A 64-bit integer of ``parts`` that is the same in every process (Python's ``hash`` is salted)."""
    return _hash64("\x1f".join(str(p) for p in parts))


def _hash64(text: str) -> int:
    """64 bits of blake2b of ``text`` (:func:`stable_key` of parts joined)."""
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little")


def _mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """splitmix64's finaliser, elementwise (wrapping uint64 arithmetic)."""
    z = x + _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    out: NDArray[np.uint64] = z ^ (z >> np.uint64(31))
    return out


def _mix64_int(x: int) -> int:
    """:func:`_mix64` of one Python integer (the same bits)."""
    mask = (1 << 64) - 1
    z = (x + 0x9E3779B97F4A7C15) & mask
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    return z ^ (z >> 31)


def way_uniforms(
    osm_id: NDArray[np.int64], key: int | NDArray[np.uint64], salt: int | tuple[int, ...]
) -> F64:
    """(L,) uniforms in [0, 1), one per way: a function of (``key``, ``salt``, the way's id) only.

    ``key``: one integer, or one per way (L,) (a batch of samples from several cities). With a tuple
    of salts, (len(salts), L): one row per salt, in one pass.
    """
    salts = (salt,) if isinstance(salt, int) else salt
    mult = [x * 0x632BE59BD9B4E019 % (1 << 64) for x in salts]
    # arrays only (ndim >= 1): numpy's uint64 array arithmetic wraps without a warning
    if isinstance(key, int):  # one city's batch (BatchContext.line_keys): its key mixed once
        k = np.array([_mix64_int(key ^ m) for m in mult], np.uint64)[:, None]
    else:
        k = _mix64(np.asarray(key, np.uint64)[None, :] ^ np.array(mult, np.uint64)[:, None])
    h = _mix64(np.asarray(osm_id, np.int64).view(np.uint64)[None, :] ^ k)
    h = h[0] if isinstance(salt, int) else h
    out: F64 = (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
    return out


@dataclass(frozen=True)
class BatchContext:
    """What a batch's corruptions may key their draws on, per sample, and the range of their output."""

    seed: int
    epoch: int
    tokens: tuple[str, ...]
    cities: tuple[str, ...]
    poses: F64  # (B, 3) the egos' poses in the map frame (x_m, y_m, yaw_rad)
    tile: TileSpec  # the range of the polylines (the store's SD tile, margin included)
    keys: NDArray[np.uint64]  # (B,) each sample's key: a hash of (seed, epoch, its token)

    @classmethod
    def create(
        cls,
        seed: int,
        epoch: int,
        tokens: tuple[str, ...],
        cities: tuple[str, ...],
        poses: F64,
        tile: TileSpec,
    ) -> BatchContext:
        """The context of a batch, its samples' keys hashed once."""
        prefix = f"sample\x1f{seed}\x1f{epoch}\x1f"  # stable_key("sample", seed, epoch, t), token by token
        keys = np.array([_hash64(prefix + t) for t in tokens], np.uint64)
        return cls(seed, epoch, tokens, cities, poses, tile, keys)

    @property
    def n_samples(self) -> int:
        """B."""
        return len(self.tokens)

    def subset(self, rows: NDArray[np.int64]) -> BatchContext:
        """The context of samples ``rows`` only."""
        r = rows.tolist()
        return BatchContext(
            self.seed,
            self.epoch,
            tuple(self.tokens[k] for k in r),
            tuple(self.cities[k] for k in r),
            self.poses[rows],
            self.tile,
            self.keys[rows],
        )

    def city_key(self, city: str, member: str) -> int:
        """The key of a city-level member's draws in ``city``."""
        return stable_key("city", self.seed, self.epoch, city, member)

    def line_keys(self, member: str, line_sample: NDArray[np.int64]) -> int | NDArray[np.uint64]:
        """The city key of ``member`` for each line (its sample's city), or one key for one city."""
        if len(set(self.cities)) == 1:
            return self.city_key(self.cities[0], member)
        return self.city_keys(member)[line_sample]

    def city_keys(self, member: str) -> NDArray[np.uint64]:
        """(B,) each sample's city key of ``member``."""
        keys = {c: self.city_key(c, member) for c in set(self.cities)}
        return np.array([keys[c] for c in self.cities], np.uint64)

    def sample_uniforms(self, member: str, n: int, rows: NDArray[np.int64] | None = None) -> F64:
        """(B, n) uniforms in [0, 1) of a per-sample member.

        Keyed by each sample's key and the member (hashed); ``rows``: of those samples only.
        """
        keys = self.keys if rows is None else self.keys[rows]
        # arrays only (ndim >= 1): numpy's uint64 array arithmetic wraps without a warning
        k = _mix64(keys ^ np.uint64(_member_key(member)))
        h = _mix64(np.arange(n, dtype=np.uint64)[None, :] ^ k[:, None])
        out: F64 = (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
        return out


@functools.lru_cache(maxsize=64)
def _member_key(member: str) -> int:
    """The 64-bit key of a member's name (mixed into each sample's key)."""
    return stable_key("member", member)


__all__ = ["BatchContext", "stable_key", "way_uniforms"]
