"""A smooth non-linear deformation of a generated world: what one similarity per city cannot undo.

Real HD maps carry small non-linear deformations against OSM (a few metres over a few hundred
metres; see docs/align.md). A world can inject one, scaled so that the largest shift over the HD
extent is ``max_shift_m``: a sum of low-frequency waves, v_k sin(k_k . p + phi_k) (``waves``, the
default: one similarity cannot absorb them), or of Gaussian bumps, v_k exp(-|p - c_k|^2 / (2 sigma_k^2))
(``gaussian_bumps``: local distortions). It is recorded, like the misalignment, as the
**correction** D that maps an OSM point already corrected by the similarity, p', onto the truth:
p_true = p' + D(p') (docs/align.md, the local correction). The HD map and the ego poses stay the
truth; the OSM nodes are moved by the inverse, found by fixed-point iteration (D is smooth,
|grad D| << 1): the same as deforming the HD map and the poses by D^-1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

from sdprep.errors import ConfigError

F64 = NDArray[np.float64]


MODELS: Final = ("waves", "gaussian_bumps")


@dataclass(frozen=True)
class Deformation:
    """What deformation to inject; ``max_shift_m`` 0 (the default) injects none.

    ``scale_m``: half the waves' wavelength, or the bumps' sigma (each drawn in [0.8, 1.2] x
    ``scale_m``); ``n_components`` of them in random directions (bumps centred in the HD extent).
    Drawn from a random stream of its own, so a deformed world has the same HD map, drives and images
    as the undeformed world of the same seed.
    """

    max_shift_m: float = 0.0
    scale_m: float = 300.0
    n_components: int = 3
    model: Literal["waves", "gaussian_bumps"] = "waves"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_shift_m) and 0 <= self.max_shift_m <= 50):
            raise ConfigError(f"deformation max_shift_m must be in [0, 50] m, got {self.max_shift_m!r}")
        if not (math.isfinite(self.scale_m) and self.scale_m >= 20):
            raise ConfigError(f"deformation scale_m must be >= 20 m, got {self.scale_m!r}")
        if not 1 <= self.n_components <= 64:
            raise ConfigError(f"deformation n_components must be in [1, 64], got {self.n_components!r}")
        if self.model not in MODELS:
            raise ConfigError(f"deformation model must be one of {MODELS}, got {self.model!r}")

    @property
    def enabled(self) -> bool:
        """Whether this injects anything."""
        return self.max_shift_m > 0

    def realise(self, extent: tuple[float, float, float, float], seed: int) -> DeformationField:
        """The field for a world of HD ``extent`` (x_min, y_min, x_max, y_max) and ``seed``."""
        rng = np.random.default_rng([seed, 0x5DEF])
        x0, y0, x1, y1 = extent
        n = self.n_components
        size = self.scale_m * rng.uniform(0.8, 1.2, n)
        if self.model == "waves":
            heading = rng.uniform(0.0, 2.0 * np.pi, n)
            k = (np.pi / size)[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
            params = np.column_stack([k, rng.uniform(0.0, 2.0 * np.pi, n)])
        else:
            params = np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), size])
        angle = rng.uniform(0.0, 2.0 * np.pi, n)
        vec = rng.uniform(0.5, 1.0, n)[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        unit = DeformationField(self.model, params, vec)
        gx, gy = np.meshgrid(np.linspace(x0, x1, 91), np.linspace(y0, y1, 73))
        peak = float(
            np.linalg.norm(unit.displacement(np.column_stack([gx.ravel(), gy.ravel()])), axis=1).max()
        )
        return DeformationField(
            self.model, params, vec * (self.max_shift_m / peak), self.max_shift_m, self.scale_m
        )


# JSON names of the three parameters of a component, per model
_PARAMS: Final = {
    "waves": ("kx_rad_per_m", "ky_rad_per_m", "phase_rad"),
    "gaussian_bumps": ("x_m", "y_m", "sigma_m"),
}


@dataclass(frozen=True)
class DeformationField:
    """A realised deformation: ``params`` (K, 3) and displacement vectors (K, 2) metres of its components.

    ``params`` per component: waves (kx, ky) rad/m and phase rad; bumps centre (x, y) m and sigma m.
    """

    model: str
    params: F64
    vectors_m: F64
    max_shift_m: float = 0.0
    scale_m: float = 0.0

    def displacement(self, points: F64) -> F64:
        """D at ``points`` (N, 2), map frame: the correction from OSM (after the similarity) to the truth."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self.model == "waves":
            w = np.sin(p @ self.params[:, :2].T + self.params[None, :, 2])
        else:
            d2 = ((p[:, None, :] - self.params[None, :, :2]) ** 2).sum(axis=2)
            w = np.exp(-0.5 * d2 / self.params[None, :, 2] ** 2)
        out: F64 = w @ self.vectors_m
        return out

    def inverse_apply(self, truth: F64, iterations: int = 30) -> F64:
        """The points y with y + D(y) = ``truth`` (N, 2): where an OSM mapper of the deformed map put them."""
        x = np.asarray(truth, dtype=np.float64).reshape(-1, 2)
        y = x - self.displacement(x)
        for _ in range(iterations):
            y = x - self.displacement(y)
        return y

    def to_dict(self) -> dict[str, Any]:
        """As ``world.json`` records it (``deformation``)."""
        names = _PARAMS[self.model]
        return {
            "model": self.model,
            "max_shift_m": self.max_shift_m,
            "scale_m": self.scale_m,
            "components": [
                {
                    **{k: float(v) for k, v in zip(names, p, strict=True)},
                    "dx_m": float(v[0]),
                    "dy_m": float(v[1]),
                }
                for p, v in zip(self.params, self.vectors_m, strict=True)
            ],
        }

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> DeformationField:
        """From ``world.json``'s ``deformation`` object."""
        names = _PARAMS[doc["model"]]
        comps = doc["components"]
        return cls(
            doc["model"],
            np.array([[c[k] for k in names] for c in comps], dtype=np.float64),
            np.array([[c["dx_m"], c["dy_m"]] for c in comps], dtype=np.float64),
            float(doc["max_shift_m"]),
            float(doc["scale_m"]),
        )
