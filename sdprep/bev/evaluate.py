"""``sdprep evaluate``: IoU per class and distance band with the raw pixel counts, and merging evaluations.

An evaluation covers one sample range of one store (``samples``, default the whole store); under
torchrun every rank evaluates its shards of that range and the counts are summed over the ranks
(all_reduce), so the result is the same as one process's. The JSON (``schemas/evaluate.schema.json``)
holds the IoU table and the integer intersection / union counts behind it; :func:`merge_evaluations`
adds the counts of evaluations of disjoint parts (ranges of a store, or other stores) and recomputes
the IoU from them, so the merge of the parts equals one evaluation of the whole. docs/model.md.

With ``sd_corruption`` the SD prior is corrupted (:mod:`sdprep.sdprior`, ``sd_corruption`` in the
JSON); with ``robustness`` every member of the suite is evaluated at severities 1, 2 and 3 beside the
clean table (``robustness`` {name: {level: {"iou", "counts"}}}, merged like the clean counts) and
``robustness_score`` {name: the mean over the levels of corrupted / clean mean IoU}, MapBench's
resilience form.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import torch

from sdprep import __version__
from sdprep.atomic import sha256_of, write_json_atomic
from sdprep.bev.checkpoint import load_checkpoint
from sdprep.bev.config import EvalOptions
from sdprep.bev.dataset import StoreDataset
from sdprep.bev.distributed import Ranks, rank_share
from sdprep.bev.loader import make_loader
from sdprep.bev.metrics import Counts, IouMeter, add_counts, format_table, iou_table
from sdprep.bev.model import BlosBev
from sdprep.bev.noise import SdNoise
from sdprep.errors import ConfigError, InputFileError
from sdprep.schema import validate
from sdprep.sdprior import NAMES, SEVERITIES, CorruptionSpec, parse_corruption_spec
from sdprep.store import open_store

SCHEMA: Final = "evaluate"
SCHEMA_VERSION: Final = 1
# Fields that must agree for evaluations to be merged: the same model under the same test conditions.
MERGE_KEYS: Final = ("variant", "checkpoint_sha256", "noise", "seed", "sd_corruption")


@dataclass(frozen=True)
class SampleRange:
    """Samples ``start`` .. ``stop`` - 1 of a store (``--samples START:STOP``; None: an open end)."""

    start: int | None = None
    stop: int | None = None

    @classmethod
    def parse(cls, text: str) -> SampleRange:
        """``START:STOP``, ``START:`` or ``:STOP`` (non-negative sample indices; STOP excluded)."""
        parts = text.split(":")
        try:
            if len(parts) != 2:
                raise ValueError
            start, stop = (int(p) if p.strip() else None for p in parts)
        except ValueError:
            raise ConfigError(
                f"--samples {text!r}: use START:STOP (e.g. 0:100, 100: or :100), sample indices of the store"
            ) from None
        return cls(start, stop)

    def resolve(self, n_samples: int, store: str) -> tuple[int, int]:
        """(start, stop) within a store of ``n_samples``; an empty or out-of-range part is an error."""
        start = 0 if self.start is None else self.start
        stop = n_samples if self.stop is None else self.stop
        if not 0 <= start < stop <= n_samples:
            given = f"{'' if self.start is None else self.start}:{'' if self.stop is None else self.stop}"
            raise ConfigError(
                f"--samples {given} of {store}: the store has samples 0:{n_samples}; "
                "give a non-empty START:STOP within it"
            )
        return start, stop


def _to(batch: dict[str, torch.Tensor], device: str) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def evaluate_model(
    model: BlosBev, ds: StoreDataset, batch_size: int = 4, workers: int = 0, device: str = "cpu"
) -> dict[str, dict[str, float | None]]:
    """IoU table of ``model`` on every sample of ``ds`` (one process)."""
    return iou_table(count_model(model, ds, batch_size, workers, device))


def count_model(
    model: BlosBev, ds: StoreDataset, batch_size: int = 4, workers: int = 0, device: str = "cpu"
) -> Counts:
    """Intersection and union pixel counts of ``model`` on every sample of ``ds`` (fp32, no autocast)."""
    meter = IouMeter(list(ds.manifest.gt_channels), ds.tile.column_centres_x_m())
    model.eval()
    with torch.no_grad():
        for batch in make_loader(ds, batch_size, workers, shuffle=False, pin_memory=device != "cpu"):
            batch = _to(batch, device)
            meter.update(model(batch), batch["gt"])
    return meter.counts()


def _sum_over_ranks(counts: Counts, ranks: Ranks) -> Counts:
    """Every rank's counts added up (one int64 all_reduce); the same table on every rank."""
    keys = [(cls, band, k) for cls, row in counts.items() for band in row for k in ("intersection", "union")]
    flat = ranks.sum(torch.tensor([counts[c][b][k] for c, b, k in keys], dtype=torch.int64))
    out: Counts = {cls: {band: {} for band in row} for cls, row in counts.items()}
    for (c, b, k), v in zip(keys, flat.tolist(), strict=True):
        out[c][b][k] = int(v)
    return out


def evaluate(
    store: str | Path,
    checkpoint: Path,
    out: Path | None = None,
    noise: bool = False,
    seed: int = SdNoise.seed,
    batch_size: int = EvalOptions.batch_size,
    workers: int = EvalOptions.workers,
    device: str = EvalOptions.device,
    samples: SampleRange | None = None,
    log: Callable[[str], object] | None = None,
    sd_corruption: str | CorruptionSpec | None = None,
    robustness: bool = False,
) -> dict[str, Any]:
    """The evaluation document of a checkpoint on (part of) a store; rank 0 writes it to ``out``.

    ``samples`` picks a part of the store (default: all of it); ``noise`` applies the fixed per-sample
    SD shifts of ``seed``. Under torchrun (WORLD_SIZE > 1) each rank evaluates every WORLD_SIZE-th
    shard of the part on its device and the counts are summed over the ranks before the IoU is taken.
    ``log``: rank 0 reports there what was evaluated and the IoU table (``sdprep evaluate`` prints it).
    ``sd_corruption``: a SPEC or :class:`sdprep.sdprior.CorruptionSpec` (its seed, or ``seed`` where
    the SPEC has no ``seed=``); ``robustness``: also every member at every severity (module docstring).
    """
    EvalOptions(batch_size, workers, device)  # validated: one line naming the option
    spec = (
        parse_corruption_spec(sd_corruption, seed=seed) if isinstance(sd_corruption, str) else sd_corruption
    )
    if robustness and spec is not None:
        raise ConfigError(
            "evaluate --robustness runs every corruption against the clean table: give no --sd-corruption"
        )
    ranks = Ranks.start(device)
    try:
        # the part is checked against the store before the checkpoint is read (and its load line printed)
        n_samples = open_store(store).manifest.n_samples
        start, stop = (samples or SampleRange()).resolve(n_samples, str(store))
        model = load_checkpoint(checkpoint, "evaluate --checkpoint").to(ranks.device)
        sd_noise = SdNoise(seed=seed) if noise else None
        ds = StoreDataset(store, cameras=model.cfg.uses_cameras, noise=sd_noise, sd_corruption=spec)
        ds.indices = rank_share(list(range(start, stop)), ds.shard, ranks.rank, ranks.world_size)
        counts = _sum_over_ranks(count_model(model, ds, batch_size, workers, ranks.device), ranks)
        robust: dict[str, dict[str, dict[str, Any]]] = {}
        for name in NAMES if robustness else ():
            robust[name] = {}
            for level in SEVERITIES:
                one = CorruptionSpec(((name, float(level)),), seed)
                ds_c = StoreDataset(store, cameras=model.cfg.uses_cameras, noise=sd_noise, sd_corruption=one)
                ds_c.indices = ds.indices
                c = _sum_over_ranks(count_model(model, ds_c, batch_size, workers, ranks.device), ranks)
                robust[name][str(level)] = {"iou": iou_table(c), "counts": c}
    finally:
        ranks.close()
    result: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "sdprep_version": __version__,
        "store": str(store),
        "checkpoint": str(checkpoint),
        "checkpoint_sha256": sha256_of(Path(checkpoint)),
        "variant": model.cfg.variant,
        "noise": noise,
        "seed": seed,
        "parts": [{"store": str(store), "samples": [start, stop]}],
        "n_samples": stop - start,
        "world_size": ranks.world_size,
        "iou": (table := iou_table(counts)),
        "counts": counts,
        "sd_corruption": None if spec is None else spec.to_text(),
    }
    if robustness:
        result["robustness"] = robust
        result["robustness_score"] = robustness_scores(result["iou"], robust)
    validate(SCHEMA, result, "the evaluation")
    if out is not None and ranks.writes:
        write_json_atomic(Path(out), result)
    if log is not None and ranks.writes:
        on = f" on {ranks.world_size} ranks" if ranks.distributed else ""
        log(
            f"{model.cfg.variant} on {store} samples {start}:{stop}{on}"
            + (f" with SD noise (seed {seed})" if noise else "")
            + (f" with SD corruption {result['sd_corruption']}" if spec is not None else "")
        )
        log(format_table(table))
        if robustness:
            log(format_robustness(result))
    return result


def _percent(table: dict[str, dict[str, float | None]]) -> str:
    v = table["mean"]["all"]
    return "-" if v is None else f"{100 * v:.1f}"


def robustness_scores(
    clean: dict[str, dict[str, float | None]], robust: dict[str, dict[str, dict[str, Any]]]
) -> dict[str, float | None]:
    """Per member: the mean over its levels of (mean IoU corrupted / mean IoU clean), band ``all``.

    MapBench's resilience form; None where the clean mean IoU is 0 or undefined.
    """
    base = clean["mean"]["all"]
    out: dict[str, float | None] = {}
    for name, levels in robust.items():
        vals: list[float] = [v for lv in levels.values() if (v := lv["iou"]["mean"]["all"]) is not None]
        ok = base is not None and base > 0 and len(vals) == len(levels)
        out[name] = sum(vals) / (len(vals) * base) if ok and base is not None else None
    return out


def format_robustness(doc: dict[str, Any]) -> str:
    """The robustness table: per member its mean IoU at each severity and its score."""
    levels = [str(lv) for lv in SEVERITIES]
    lines = [f"{'SD corruption':<16}" + "".join(f"{'level ' + lv:>10}" for lv in levels) + f"{'score':>10}"]
    lines.append(f"{'clean':<16}" + f"{_percent(doc['iou']):>10}" * len(levels) + f"{'1.00':>10}")
    for name, row in doc["robustness"].items():
        score = doc["robustness_score"][name]
        cells = "".join(f"{_percent(row[lv]['iou']):>10}" for lv in levels)
        lines.append(f"{name:<16}{cells}{'-' if score is None else f'{score:.2f}':>10}")
    return "\n".join(lines)


def read_evaluation(path: Path) -> dict[str, Any]:
    """An evaluation JSON written by ``sdprep evaluate``, validated against its schema."""
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InputFileError(
            f"evaluation {path} not found: give the --out file of `sdprep evaluate`"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputFileError(f"evaluation {path} is not readable JSON ({exc})") from None
    validate(SCHEMA, doc, f"evaluation {path}")
    return dict(doc)


def _check_mergeable(docs: list[tuple[str, dict[str, Any]]]) -> None:
    """Same model and test conditions, same classes, no sample of a store in two parts."""
    (first_name, first), *rest = docs
    for name, doc in rest:
        for key in MERGE_KEYS:
            if doc.get(key) != first.get(key):
                raise ConfigError(
                    f"cannot merge {name} with {first_name}: {key} differs ({doc.get(key)!r} vs "
                    f"{first.get(key)!r}); merge evaluations of one checkpoint under the same --noise / "
                    "--seed / --sd-corruption"
                )
        if set(doc["counts"]) != set(first["counts"]):
            raise ConfigError(f"cannot merge {name} with {first_name}: the classes differ")
        if _levels_of(doc) != _levels_of(first):
            raise ConfigError(
                f"cannot merge {name} with {first_name}: one has a robustness table the other lacks, or "
                "another one; merge evaluations run with the same --robustness"
            )
    seen: dict[str, list[tuple[int, int, str]]] = {}
    for name, doc in docs:
        for part in doc["parts"]:
            lo, hi = part["samples"]
            for a, b, other in seen.get(part["store"], []):
                if lo < b and a < hi:
                    raise ConfigError(
                        f"cannot merge {name} with {other}: both hold samples {max(lo, a)}:{min(hi, b)} of "
                        f"{part['store']}; merge evaluations of disjoint --samples ranges"
                    )
            seen.setdefault(part["store"], []).append((lo, hi, name))


def _levels_of(doc: dict[str, Any]) -> dict[str, list[str]] | None:
    rob = doc.get("robustness")
    return None if rob is None else {name: sorted(row) for name, row in rob.items()}


Robustness = dict[str, dict[str, dict[str, Any]]]  # member -> level -> {"iou", "counts"}


def sum_robustness(tables: list[Robustness]) -> Robustness:
    """Robustness tables (``doc["robustness"]``) of the same members and levels, their counts added.

    Per (member, level) the pixel counts of every table summed and the IoU taken of the sum (what
    :func:`merge_evaluations` does for disjoint parts; a pooling over seeds, for the same samples).
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for name, row in tables[0].items():
        out[name] = {}
        for level in row:
            c: Counts = row[level]["counts"]
            for table in tables[1:]:
                c = add_counts(c, table[name][level]["counts"])
            out[name][level] = {"iou": iou_table(c), "counts": c}
    return out


def merge_evaluations(docs: list[dict[str, Any]], names: list[str] | None = None) -> dict[str, Any]:
    """One evaluation from evaluations of disjoint parts: counts added exactly, IoU recomputed.

    ``docs`` are evaluation documents (:func:`evaluate`, :func:`read_evaluation`) of one checkpoint
    (same sha256), the same noise and seed, and parts that share no sample of a store; ``names`` (e.g.
    their files) name them in errors. The result has the schema of one evaluation: ``parts`` lists
    every part, ``store`` is their store (None when they span several), ``n_samples`` the total.
    """
    if not docs:
        raise ConfigError("evaluate --merge: give at least one evaluation JSON")
    named = list(zip(names or [f"evaluation {i}" for i in range(len(docs))], docs, strict=True))
    _check_mergeable(named)
    counts: Counts = docs[0]["counts"]
    for doc in docs[1:]:
        counts = add_counts(counts, doc["counts"])
    robust = sum_robustness([d["robustness"] for d in docs]) if "robustness" in docs[0] else None
    parts = sorted((p for d in docs for p in d["parts"]), key=lambda p: (p["store"], p["samples"][0]))
    stores = {p["store"] for p in parts}
    merged: dict[str, Any] = {
        **{k: docs[0].get(k) for k in ("checkpoint", *MERGE_KEYS)},
        "schema_version": SCHEMA_VERSION,
        "sdprep_version": __version__,
        "store": stores.pop() if len(stores) == 1 else None,
        "parts": parts,
        "n_samples": sum(d["n_samples"] for d in docs),
        "world_size": None,
        "iou": iou_table(counts),
        "counts": counts,
    }
    if robust is not None:
        merged["robustness"] = robust
        merged["robustness_score"] = robustness_scores(merged["iou"], robust)
    validate(SCHEMA, merged, "the merged evaluation")
    return merged


def merge_files(paths: list[Path], out: Path | None = None) -> dict[str, Any]:
    """:func:`merge_evaluations` of evaluation files; written to ``out`` (atomically) when given."""
    merged = merge_evaluations([read_evaluation(p) for p in paths], [str(p) for p in paths])
    if out is not None:
        write_json_atomic(Path(out), merged)
    return merged


__all__ = [
    "SampleRange",
    "count_model",
    "evaluate",
    "evaluate_model",
    "format_robustness",
    "merge_evaluations",
    "merge_files",
    "read_evaluation",
    "robustness_scores",
    "sum_robustness",
]
