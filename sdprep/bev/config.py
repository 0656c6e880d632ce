"""The configurations of the torch side: the model's sizes and one training run.

Importable without torch, so the CLI builds its options (choices, defaults) from here and nowhere
else. Both configs travel inside a checkpoint as plain JSON-able dicts (:meth:`ModelConfig.to_dict`,
:meth:`TrainConfig.to_dict`), never as pickled objects (docs/model.md, "Checkpoints").
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Final, Literal, get_args

from sdprep.errors import ConfigError

Variant = Literal["lss", "sd_only", "add", "concat", "cross_attn"]
# The paper's rows: LSS only, SD only and the three fusions (docs/contract.md section 7).
VARIANTS: Final[tuple[Variant, ...]] = get_args(Variant)
SCHEDULES: Final = ("cosine", "constant")
DEVICES: Final = ("cpu", "cuda")
# The cosine schedule decays the learning rate to this fraction of its peak (docs/model.md).
FINAL_LR_FRACTION: Final = 0.02


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the model; defaults are the paper's settings (6 x 128 x 352 images, 400 x 96 m at 1 m)."""

    variant: Variant = "concat"
    n_classes: int = 4
    sd_channels: int = 1
    bev_hw: tuple[int, int] = (96, 400)
    res_m: float = 1.0
    x_min_m: float = -200.0
    y_min_m: float = -48.0
    image_hw: tuple[int, int] = (128, 352)
    depth_m: tuple[float, float, float] = (4.0, 45.0, 1.0)  # LSS: 4-45 m in 1 m bins
    cam_channels: int | None = None  # context channels lifted into the BEV grid; None: ``width``
    width: int = 64  # BEV / SD encoder and image-trunk channels scale with it (64: the paper's sizes)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown model {self.variant!r}; known: {', '.join(VARIANTS)}")
        if self.bev_hw[0] % 8 or self.bev_hw[1] % 8:
            raise ConfigError(f"the BEV grid {self.bev_hw} must be divisible by 8")

    @property
    def lifted_channels(self) -> int:
        """Context channels per frustum cell (``cam_channels``, default ``width``)."""
        return self.width if self.cam_channels is None else self.cam_channels

    @property
    def uses_cameras(self) -> bool:
        """Whether the camera branch exists."""
        return self.variant != "sd_only"

    @property
    def uses_sd(self) -> bool:
        """Whether the SD branch exists."""
        return self.variant != "lss"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (tuples as lists), as a checkpoint stores them."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> ModelConfig:
        """The config :meth:`to_dict` wrote (lists or tuples); a missing or unknown key is a ConfigError."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(doc) - names)
        if unknown:
            raise ConfigError(f"unknown model-config keys {unknown} (known: {sorted(names)})")
        try:
            values: dict[str, Any] = {
                k: tuple(v) if isinstance(v, list | tuple) else v for k, v in doc.items()
            }
            return cls(**values)
        except TypeError as exc:  # a value of the wrong kind, e.g. a number where a pair belongs
            raise ConfigError(f"model config {doc}: {exc}") from None


@dataclass(frozen=True)
class TrainConfig:
    """One training run (``sdprep train``; the CLI takes its defaults from here)."""

    store: str | Path  # a folder or an object-store URL (docs/scale.md)
    out: Path
    variant: Variant = "concat"
    val_store: str | Path | None = None
    epochs: int = 10
    batch_size: int = 4
    lr: float = 1e-3
    weight_decay: float = 1e-4
    device: str = "cpu"
    workers: int = 2
    noise: bool = False
    seed: int = 0
    resume: bool = False
    max_minutes: float | None = None
    width: int = 64
    init_weights: tuple[Path, ...] = ()
    schedule: str = "cosine"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown model {self.variant!r}; known: {', '.join(VARIANTS)}")
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        if self.width < 4 or self.width % 4:
            raise ConfigError(f"--width must be a multiple of 4 (>= 4), got {self.width}")
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if self.device == "cuda":
            import torch

            if not torch.cuda.is_available():
                raise ConfigError("--device cuda: no CUDA device is available to torch here")

    @classmethod
    def default(cls, name: str) -> Any:
        """The default of field ``name`` (for the CLI's options)."""
        (field,) = (f for f in fields(cls) if f.name == name)
        return field.default

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (paths as strings, tuples as lists), as a checkpoint stores them."""

        def plain(v: Any) -> Any:
            if isinstance(v, tuple | list):
                return [plain(x) for x in v]
            return str(v) if isinstance(v, Path) else v

        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


@dataclass(frozen=True)
class EvalOptions:
    """How ``sdprep evaluate`` runs: per-rank batch, workers, device (the CLI's defaults come from here)."""

    batch_size: int = 4
    workers: int = 0
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.workers < 0:
            raise ConfigError(
                f"evaluate: --batch-size must be >= 1 and --workers >= 0, "
                f"got {self.batch_size} and {self.workers}"
            )
        if self.device not in DEVICES:
            raise ConfigError(f"evaluate --device must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if self.device == "cuda":
            import torch

            if not torch.cuda.is_available():
                raise ConfigError("evaluate --device cuda: no CUDA device is available to torch here")


__all__ = [
    "DEVICES",
    "EvalOptions",
    "FINAL_LR_FRACTION",
    "SCHEDULES",
    "VARIANTS",
    "ModelConfig",
    "TrainConfig",
    "Variant",
]
