"""The configurations of the torch side: the model's sizes and one training run.

Importable without torch, so the CLI builds its options (choices, defaults) from here and nowhere
else. Both configs travel inside a checkpoint as plain JSON-able dicts (:meth:`ModelConfig.to_dict`,
:meth:`TrainConfig.to_dict`), never as pickled objects (docs/model.md, "Checkpoints").

The defaults are the paper's model and recipe (docs/model.md, "Recipes"): :class:`TrainConfig`'s
field defaults *are* the ``paper`` recipe, and :data:`RECIPES` holds the ``cpu-miniature`` recipe's
values for the same fields; nothing else keeps a copy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any, Final, Literal, get_args

from sdprep.errors import ConfigError
from sdprep.sdprior.spec import parse_corruption_spec

Variant = Literal["lss", "sd_only", "add", "concat", "cross_attn"]
# The paper's rows: LSS only, SD only and the three fusions (docs/contract.md section 7).
VARIANTS: Final[tuple[Variant, ...]] = get_args(Variant)
ImageTrunkName = Literal["efficientnet-b0", "small"]
# efficientnet-b0: LSS's ImageNet trunk (efficientnet-pytorch); small: an 8-conv stack for CPU tests.
IMAGE_TRUNKS: Final[tuple[ImageTrunkName, ...]] = get_args(ImageTrunkName)
Optimizer = Literal["adam", "adamw"]
OPTIMIZERS: Final[tuple[Optimizer, ...]] = get_args(Optimizer)
Recipe = Literal["paper", "cpu-miniature"]
RECIPE_NAMES: Final[tuple[Recipe, ...]] = get_args(Recipe)
SCHEDULES: Final = ("cosine", "constant")
DEVICES: Final = ("cpu", "cuda")
# The cosine schedule decays the learning rate to this fraction of its peak (docs/model.md).
FINAL_LR_FRACTION: Final = 0.02
# efficientnet-pytorch's ImageNet B0 file (its utils.url_map; sdprep never downloads it) and the
# 8 hex digits in its name, by torch.hub's naming convention the start of the file's sha256.
B0_IMAGENET_FILE: Final = "efficientnet-b0-355c32eb.pth"
B0_IMAGENET_URL: Final = (
    "https://github.com/lukemelas/EfficientNet-PyTorch/releases/download/1.0/" + B0_IMAGENET_FILE
)
B0_IMAGENET_SHA256_PREFIX: Final = "355c32eb"
# The SD noise's bounds and seed (:class:`sdprep.bev.noise.SdNoise`'s defaults; the paper's robustness
# test: a shift in a 10 m disc, a yaw within +-10 deg).
SD_NOISE_MAX_SHIFT_M: Final = 10.0
SD_NOISE_MAX_YAW_DEG: Final = 10.0
SD_NOISE_SEED: Final = 0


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
    width: int = 64  # C of the channel plan: BEV / SD encoders give (H/2, 2C) and (H/8, 8C)
    image_trunk: ImageTrunkName = "efficientnet-b0"  # LSS's trunk; "small" for CPU tests

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown model {self.variant!r}; known: {', '.join(VARIANTS)}")
        if self.image_trunk not in IMAGE_TRUNKS:
            raise ConfigError(f"unknown image trunk {self.image_trunk!r}; known: {', '.join(IMAGE_TRUNKS)}")
        if self.bev_hw[0] % 8 or self.bev_hw[1] % 8:
            raise ConfigError(f"the BEV grid {self.bev_hw} must be divisible by 8")
        if self.width < 4 or self.width % 4:
            raise ConfigError(f"--width must be a multiple of 4 (>= 4), got {self.width}")
        stride = 32 if self.image_trunk == "efficientnet-b0" else 16  # B0 joins strides 16 and 32
        if self.image_hw[0] % stride or self.image_hw[1] % stride:
            raise ConfigError(
                f"image size {self.image_hw} must be divisible by {stride} for the {self.image_trunk} trunk"
            )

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
    """One training run (``sdprep train``; the CLI takes its defaults from here).

    The defaults of the recipe fields (:data:`RECIPE_FIELDS`) are the paper's recipe: Adam, weight
    decay 1e-7, lr 1e-3, 200k steps, batch 4 (as LSS), the EfficientNet-B0 trunk, C = 64, a constant
    learning rate and LSS's gradient clipping at norm 5. :meth:`from_recipe` applies a named recipe
    and then the fields given explicitly. The budget: training ends at ``epochs``, ``steps`` or
    ``max_minutes``, whichever comes first (None: no such limit; at least one must be set).
    """

    store: str | Path  # a folder or an object-store URL (docs/scale.md)
    out: Path
    variant: Variant = "concat"
    val_store: str | Path | None = None
    recipe: Recipe = "paper"  # the recipe the other values started from (recorded in the log)
    epochs: int | None = None
    steps: int | None = 200_000
    batch_size: int = 4
    lr: float = 1e-3
    weight_decay: float = 1e-7
    optimizer: Optimizer = "adam"
    max_grad_norm: float | None = 5.0  # LSS clips the gradient norm at 5 (None: no clipping)
    device: str = "cpu"
    workers: int = 2
    noise: bool = False
    seed: int = 0
    sd_corruption: str | None = None  # a SPEC (docs/model.md, "SD corruptions"); its seed, or ``seed``
    resume: bool = False
    max_minutes: float | None = None
    width: int = 64
    image_trunk: ImageTrunkName = "efficientnet-b0"
    image_weights: Path | None = None  # efficientnet-pytorch's ImageNet B0 file, local only
    init_weights: tuple[Path, ...] = ()
    schedule: str = "constant"

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ConfigError(f"unknown model {self.variant!r}; known: {', '.join(VARIANTS)}")
        if self.recipe not in RECIPE_NAMES:
            raise ConfigError(f"unknown recipe {self.recipe!r}; known: {', '.join(RECIPE_NAMES)}")
        if self.epochs is None and self.steps is None and self.max_minutes is None:
            raise ConfigError("no budget: give --epochs, --steps or --max-minutes")
        for name in ("epochs", "steps", "batch_size"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ConfigError(f"{name} must be >= 1, got {value}")
        if not self.lr > 0:
            raise ConfigError(f"lr must be > 0, got {self.lr}")
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.max_grad_norm is not None and not self.max_grad_norm > 0:
            raise ConfigError(f"max_grad_norm must be > 0 (or None), got {self.max_grad_norm}")
        if self.sd_corruption is not None:
            parse_corruption_spec(self.sd_corruption, seed=self.seed)  # one line naming the bad part
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"schedule must be one of {', '.join(SCHEDULES)}, got {self.schedule!r}")
        if self.width < 4 or self.width % 4:
            raise ConfigError(f"--width must be a multiple of 4 (>= 4), got {self.width}")
        if self.image_trunk not in IMAGE_TRUNKS:
            raise ConfigError(f"unknown image trunk {self.image_trunk!r}; known: {', '.join(IMAGE_TRUNKS)}")
        b0_cameras = self.image_trunk == "efficientnet-b0" and self.variant != "sd_only"
        if self.image_weights is not None and not b0_cameras:
            raise ConfigError(
                f"--image-weights {self.image_weights}: ImageNet weights fit the efficientnet-b0 trunk of a "
                f"camera model; this run is {self.variant} with the {self.image_trunk} trunk "
                "(use --image-trunk efficientnet-b0 and a model other than sd_only)"
            )
        if self.device not in DEVICES:
            raise ConfigError(f"device must be one of {', '.join(DEVICES)}, got {self.device!r}")
        if self.device == "cuda":
            import torch

            if not torch.cuda.is_available():
                raise ConfigError("--device cuda: no CUDA device is available to torch here")

    @classmethod
    def from_recipe(cls, recipe: Recipe, store: str | Path, out: Path, **explicit: Any) -> TrainConfig:
        """``recipe``'s values, then every field given in ``explicit`` (explicit flags win)."""
        if recipe not in RECIPES:
            raise ConfigError(f"unknown recipe {recipe!r}; known: {', '.join(RECIPE_NAMES)}")
        return cls(store=store, out=out, recipe=recipe, **{**RECIPES[recipe], **explicit})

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


def check_evaluate_mode(
    merge: bool,
    merge_files: tuple[Path, ...],
    store: str | None,
    checkpoint: Path | None,
    samples: str | None,
) -> None:
    """That ``evaluate`` is asked for one of its two modes: a store and a checkpoint, or a merge.

    ``merge``: merge the evaluation JSONs ``merge_files`` (then no ``store``, ``checkpoint`` or
    ``samples``); else evaluate ``checkpoint`` on ``store`` (then no files to merge).
    """
    if merge:
        if store is not None or checkpoint is not None or samples is not None:
            raise ConfigError(
                "evaluate --merge takes evaluation JSONs only, no --store / --checkpoint / --samples"
            )
        return
    if merge_files:
        raise ConfigError(
            f"evaluate: unexpected arguments {' '.join(map(str, merge_files))} (they need --merge)"
        )
    if store is None or checkpoint is None:
        raise ConfigError("evaluate needs --store and --checkpoint (or --merge EVAL.json ...)")


# The fields a recipe sets (the rest, e.g. --store or --seed, are the run's own).
RECIPE_FIELDS: Final = (
    "optimizer",
    "lr",
    "weight_decay",
    "max_grad_norm",
    "schedule",
    "batch_size",
    "epochs",
    "steps",
    "width",
    "image_trunk",
)
RECIPES: Final[MappingProxyType[str, MappingProxyType[str, Any]]] = MappingProxyType(
    {
        # the paper's (Adam, wd 1e-7, lr 1e-3, 200k steps; batch 4, clipping and no schedule as LSS)
        "paper": MappingProxyType({name: TrainConfig.default(name) for name in RECIPE_FIELDS}),
        # the CPU settings of docs/model.md's miniature experiments (minutes, not days)
        "cpu-miniature": MappingProxyType(
            {
                "optimizer": "adamw",
                "lr": 2e-3,
                "weight_decay": 1e-4,
                "max_grad_norm": None,
                "schedule": "cosine",
                "batch_size": 8,
                "epochs": 10,
                "steps": None,
                "width": 16,
                "image_trunk": "small",
            }
        ),
    }
)
assert all(tuple(r) == RECIPE_FIELDS for r in RECIPES.values()) and tuple(RECIPES) == RECIPE_NAMES


__all__ = [
    "B0_IMAGENET_FILE",
    "B0_IMAGENET_SHA256_PREFIX",
    "B0_IMAGENET_URL",
    "DEVICES",
    "EvalOptions",
    "IMAGE_TRUNKS",
    "OPTIMIZERS",
    "RECIPES",
    "RECIPE_FIELDS",
    "RECIPE_NAMES",
    "FINAL_LR_FRACTION",
    "SCHEDULES",
    "SD_NOISE_MAX_SHIFT_M",
    "SD_NOISE_MAX_YAW_DEG",
    "SD_NOISE_SEED",
    "VARIANTS",
    "ImageTrunkName",
    "ModelConfig",
    "Optimizer",
    "Recipe",
    "TrainConfig",
    "Variant",
    "check_evaluate_mode",
]
