"""What a failing check of ``sdprep verify`` means and what to do: one table, as data.

The page ``verify`` writes (:mod:`sdprep.verify.report`) prints the row of each failed check, and
docs/real-data.md's table ("When verify fails") is this table as :func:`markdown_table` writes it
(tests/docs/test_real_data_page.py holds the two to each other). A row names its checks as
verify.json does, per-city checks without their ``<city>: `` prefix, and says which picture shows
the failure.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Final, Literal

from sdprep.verify.checks import METRIC_CHECKS, RESIDUAL_CHECK, SHIFT_CHECKS, Thresholds

# Which of verify's pictures shows a failure: the city's drawn samples (worst first by the failed
# measure) and its overview; the overview and the local-correction field; the camera sheets; none
# (the check reads the arrays, not the geometry).
Picture = Literal["samples", "overview", "cameras", "none"]


@dataclass(frozen=True)
class Advice:
    """One row: the checks it covers, how the docs name the failure, what it means, what to do.

    ``failing`` may name :class:`~sdprep.verify.checks.Thresholds` fields in ``str.format`` fields
    (``{max_sd_shift_m:g}``); ``meaning`` and ``action`` mark code with backticks.
    """

    checks: tuple[str, ...]
    failing: str
    meaning: str
    action: str
    picture: Picture

    def failing_words(self, thresholds: Thresholds) -> str:
        """``failing`` with the bounds of ``thresholds`` filled in."""
        return self.failing.format(**asdict(thresholds))


# the per-city checks' names, by the key of the pooled metric each compares
_NAME: Final[dict[str, str]] = {key: spec.name for key, spec in METRIC_CHECKS}

ADVICE: Final[tuple[Advice, ...]] = (
    Advice(
        tuple(spec.name for _, spec in SHIFT_CHECKS.values()),
        "consistent shift of the SD roads against the HD road dividers / against the GT road centres "
        "(> {max_sd_shift_m:g} m)",
        "the SD layer is displaced as a whole; the name says which estimate decided "
        "([verify.md](verify.md#which-shift-decides): the dividers where two-way SD roads lie on enough "
        "of them, else the road centres); `info <city>: two-way SD roads -> HD road dividers: dx, dy` and "
        "`info <city>: SD roads -> GT road centres: dx, dy` are the measured translations",
        "run `align --refine` (if it was not); if it was and the refinement was REJECTED (printed by "
        "align, and in the record's `refine`), the extract and the map disagree by more than the bounds: "
        "check `--city`, the extract, `--method`. Where the road centres decide and the record's divider "
        "measure (`info <city>: two-way OSM centrelines to the HD road divider`) says aligned, look at "
        "the one-way roads: their GT road centre may lie to one side of the traffic "
        "([verify.md](verify.md#why-the-road-centres-can-mislead))",
        "samples",
    ),
    Advice(
        (_NAME["sd_centre_offset_median_m"], _NAME["sd_centre_offset_p90_m"]),
        "SD centreline offset, median (> {max_centre_offset_m:g} m) or p90 (> {max_centre_offset_p90_m:g} m)",
        "SD roads far from the HD road centres, beyond what real aligned maps show",
        "look at `verify/samples/*.png` and `overview_<city>.png`; a wrong city or projection "
        "(`--method naive`) reads so",
        "samples",
    ),
    Advice(
        (_NAME["gt_centre_covered"],),
        "GT road centre within 3 m of an SD road (< {min_gt_centre_covered:.0%})",
        "the HD roads that have an OSM road nearby are mostly missed",
        "the extract lacks roads (cut too small, or filtered): redo `osmium extract` with the box "
        "`osm-bbox` prints",
        "samples",
    ),
    Advice(
        (_NAME["sd_on_road"],),
        "SD road pixels on GT road (< {min_sd_on_road:.0%})",
        "the SD roads mostly lie off the HD surface",
        "as the median offset; also an extract of another place",
        "samples",
    ),
    Advice(
        (RESIDUAL_CHECK.name,),
        "alignment residual (> {max_residual_m:g} m)",
        "align's own measure, from the record in the store",
        "run align with `--refine`; read the record's `local` (was the local correction applied?)",
        "overview",
    ),
    Advice(
        ("empty GT tiles",),
        "empty GT tiles (> {max_empty_fraction:.0%})",
        "poses off the HD map",
        "wrong `--version` / split for this dataroot, or a map expansion that does not match the tables",
        "none",
    ),
    Advice(
        ("done flags", "readable chunks", "value range 0/1"),
        "done flags, readable chunks, value range",
        "an interrupted or damaged rasterize",
        "`sdprep rasterize ... --resume` (same options); a torn shard is redone",
        "none",
    ),
    Advice(
        ("duplicate sample tokens", "non-finite poses"),
        "duplicate sample tokens, non-finite poses",
        "the split's tables list a sample twice, or an ego pose that is not a number",
        "check the dataroot's tables (`--version`, `--split`) and rasterize again",
        "none",
    ),
    Advice(
        ("manifest schema", "shapes and dtypes"),
        "manifest schema, shapes and dtypes",
        "not a store this sdprep wrote, or edited by hand",
        "rasterize again",
        "none",
    ),
    Advice(
        ("camera images",),
        "camera images",
        "a camera image the model reads (its camera-cache entry, or the JPEG under the store's dataroot) "
        "is missing or does not decode; the line names the first",
        "put the dataroot's images back where the store's `dataroot` says, or rasterize again to rebuild "
        "the camera cache",
        "none",
    ),
    Advice(
        ("camera intrinsics", "camera extrinsics", "camera ground ahead"),
        "camera intrinsics, extrinsics, ground ahead",
        "the calibration the Dataset hands the model does not fit its images (the intrinsics of another "
        "image size, an inverted or transposed `sensor_to_ego`)",
        "look at `verify/cameras/cameras_*.png`: the painted GT slides off the road in the wrong camera; "
        "check the dataroot's calibration and rasterize again",
        "cameras",
    ),
)

_BY_CHECK: Final[dict[str, Advice]] = {name: a for a in ADVICE for name in a.checks}


def advice_for(check: str) -> Advice | None:
    """The row of the check named ``check`` (a per-city check without its ``<city>: `` prefix)."""
    return _BY_CHECK.get(check)


def markdown_table(thresholds: Thresholds | None = None) -> str:
    """docs/real-data.md's table "When verify fails": one row per :data:`ADVICE` entry."""
    th = thresholds or Thresholds()
    lines = ["| failing check | what it means | what to do |", "| --- | --- | --- |"]
    lines += [f"| {a.failing_words(th)} | {a.meaning} | {a.action} |" for a in ADVICE]
    return "\n".join(lines)
