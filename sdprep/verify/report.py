"""The page of ``sdprep verify``: ``OUT/index.html``, the verdict and what to do about it on one screen.

A static page: no server, nothing fetched (inline CSS; the PNGs verify wrote beside it, referenced by
their paths under ``OUT``). A few lines of inline script mark any picture that did not load, so a
page copied without its folder says so instead of showing empty frames. It is rendered from the
verify.json document alone (the same for a local store and one on S3, the page is always written
locally), and generically: every check of the document's list by its name, value, bound and
verdict, its city read from the ``<city>: `` its name begins with, its advice from
:mod:`sdprep.verify.advice`; a check or a metric that this module does not know still appears.

Order: the verdict and the failed checks (value, bound, city, the picture that shows it, what it
means and what to do), every check, then per city its metrics, alignment record, overview and
local-field figures, camera sheets and sample overlays (worst first by the first failed measure of
the city; :data:`MAX_OVERLAYS` shown, the rest listed with links), the cameras and integrity last.
"""

from __future__ import annotations

import html
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import cv2

from sdprep.align.pipeline import divider_line
from sdprep.atomic import atomic_path
from sdprep.records import DividerOffsets
from sdprep.verify.advice import Advice, advice_for
from sdprep.verify.checks import METRIC_CHECKS, SHIFT_CHECKS, BoundCheck

PAGE_NAME: Final = "index.html"
#: Sample overlays shown as pictures per city; the others are listed with links (docs/verify.md,
#: "The page": what a page weighs, on a 1,000-sample store).
MAX_OVERLAYS: Final = 8
#: A picture of more bytes than this is shown as a thumbnail (``thumbs/<path>.jpg``, at most
#: THUMB_WIDTH_PX wide, JPEG quality THUMB_QUALITY) linked to the full PNG: the camera sheets
#: (400-750 kB each) and the local-field figures; the sample overlays (30-60 kB) are shown as they are.
THUMB_OVER_BYTES: Final = 120_000
THUMB_WIDTH_PX: Final = 1000
THUMB_QUALITY: Final = 88
THUMB_FOLDER: Final = "thumbs"
OVERLAY_FOLDER: Final = "samples/"
CAMERA_FOLDER: Final = "cameras/"
# The per-city checks that compare one metric of a sample (the shift checks by either estimate, then
# the pooled metrics): check name -> (metric key, its check).
MEASURES: Final[dict[str, tuple[str, BoundCheck]]] = {
    spec.name: (key, spec) for key, spec in (*SHIFT_CHECKS.values(), *METRIC_CHECKS)
}

CSS: Final = """
:root { --ok: #1a7f37; --fail: #c62828; --line: #d0d7de; --soft: #f6f8fa; }
* { box-sizing: border-box; }
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: #1f2328; max-width: 1180px; margin: 0 auto; padding: 0 20px 40px; }
h1 { font-size: 1.5em; margin: 18px 0 4px; } h2 { font-size: 1.25em; margin: 28px 0 8px;
border-bottom: 1px solid var(--line); padding-bottom: 4px; } h3 { font-size: 1.05em; margin: 18px 0 6px; }
.meta { color: #59636e; font-size: 0.9em; margin: 0 0 10px; overflow-wrap: anywhere; }
nav { font-size: 0.9em; margin: 8px 0 14px; } nav a { margin-right: 12px; }
.verdict { padding: 12px 16px; border-radius: 6px; color: #fff; font-size: 1.2em; font-weight: 600; }
.verdict.pass { background: var(--ok); } .verdict.fail { background: var(--fail); }
#missing { background: #fff3cd; border: 1px solid #e0b200; padding: 8px 12px; margin-top: 10px; }
.card { border: 1px solid var(--line); border-left: 6px solid var(--fail); border-radius: 6px;
        padding: 10px 14px; margin: 12px 0; }
.card h3 { margin: 0 0 6px; }
dl.kv { display: grid; grid-template-columns: max-content 1fr; gap: 2px 14px; margin: 6px 0; }
dl.kv dt { color: #59636e; } dl.kv dd { margin: 0; overflow-wrap: anywhere; }
table { border-collapse: collapse; margin: 6px 0; font-size: 0.92em; }
th, td { border: 1px solid var(--line); padding: 3px 8px; text-align: left; vertical-align: top; }
th { background: var(--soft); } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.failed td { background: #fdecea; }
.tag { display: inline-block; min-width: 3.2em; text-align: center; border-radius: 4px; color: #fff;
       font-size: 0.85em; font-weight: 600; padding: 0 4px; }
.tag.ok { background: var(--ok); } .tag.fail { background: var(--fail); }
code { background: var(--soft); padding: 0 3px; border-radius: 3px; font-size: 0.92em; }
figure { margin: 8px 0; } figure img { display: block; width: 100%; height: auto;
border: 1px solid var(--line); } figcaption { font-size: 0.85em; color: #59636e; }
.pictures { display: grid; grid-template-columns: repeat(auto-fill, minmax(460px, 1fr)); gap: 10px; }
.wide { max-width: 900px; }
img.missing { min-height: 60px; border: 2px dashed var(--fail); }
.nopicture { color: #59636e; font-style: italic; }
@media print {
  body { max-width: none; font-size: 10pt; padding: 0; }
  nav, #missing { display: none; }
  .card, figure, tr, dl.kv { break-inside: avoid; }
  h2, h3 { break-after: avoid; }
  a { color: inherit; text-decoration: none; }
  .verdict, .tag, tr.failed td { -webkit-print-color-adjust: exact; print-color-adjust: exact; }
  .pictures { grid-template-columns: 1fr 1fr; }
}
"""

# Marks every picture that did not load (data-loaded="no", a dashed frame) and says how many.
SCRIPT: Final = """
window.addEventListener("load", function () {
  var imgs = document.images, missing = 0;
  for (var i = 0; i < imgs.length; i++) {
    var ok = imgs[i].complete && imgs[i].naturalWidth > 0;
    imgs[i].setAttribute("data-loaded", ok ? "yes" : "no");
    if (!ok) { missing++; imgs[i].classList.add("missing"); }
  }
  document.body.setAttribute("data-images", String(imgs.length));
  document.body.setAttribute("data-images-missing", String(missing));
  if (missing) {
    var note = document.getElementById("missing");
    note.textContent = missing + " of " + imgs.length + " pictures did not load: the page shows the " +
      "PNGs beside it, open it in the folder sdprep verify wrote.";
    note.hidden = false;
  }
});
"""


def esc(value: object) -> str:
    """``value`` as HTML text (quotes escaped too: safe in attributes)."""
    return html.escape(str(value), quote=True)


def inline(text: str) -> str:
    """Escaped ``text`` with its backtick spans as ``<code>``, its links to docs pages as their paths.

    The advice cites the project's docs pages as markdown links (``[verify.md](verify.md#anchor)``,
    relative to docs/); the page sits beside the store's figures, not the docs, so it names the page.
    """
    code = re.sub(r"`([^`]+)`", r"<code>\1</code>", esc(text))
    return re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r"<code>docs/\2</code>", code)


def slug(text: str) -> str:
    """An id for an anchor: letters, digits and dashes."""
    return re.sub(r"[^A-Za-z0-9]+", "-", text).strip("-").lower() or "x"


def number(value: Any) -> str:
    """A metric for a table: None -> n/a, floats to 4 significant digits, pairs as (x, y)."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "(" + ", ".join(number(v) for v in value) + ")"
    return str(value)


def words(value: Any) -> str:
    """A field of verify.json in words: lists joined (``none`` when empty), objects as ``key value``."""
    if isinstance(value, list) and not all(isinstance(v, (int, float)) for v in value):
        return ", ".join(words(v) for v in value) or "none"
    if isinstance(value, list) and not value:
        return "none"
    if isinstance(value, Mapping):
        return ", ".join(f"{k} {words(v)}" for k, v in value.items()) or "none"
    return number(value)


@dataclass(frozen=True)
class CheckView:
    """One check of verify.json's list, its city (from the name's ``<city>: ``) and its advice."""

    name: str
    passed: bool
    value: str
    threshold: str
    city: str | None
    base: str

    @property
    def advice(self) -> Advice | None:
        """Its row of :data:`sdprep.verify.advice.ADVICE`, None for a check the table lacks."""
        return advice_for(self.base)

    @property
    def measure(self) -> tuple[str, BoundCheck] | None:
        """The per-sample metric it compares (key, check), None for one that has none."""
        return MEASURES.get(self.base) if self.city is not None else None


def check_views(document: Mapping[str, Any]) -> list[CheckView]:
    """verify.json's checks in their order, each with its city where its name begins with one."""
    cities = sorted(document.get("cities") or {}, key=len, reverse=True)
    views = []
    for c in document["checks"]:
        name = str(c["name"])
        city = next((k for k in cities if name.startswith(f"{k}: ")), None)
        base = name[len(city) + 2 :] if city is not None else name
        views.append(CheckView(name, bool(c["passed"]), str(c["value"]), str(c["threshold"]), city, base))
    return views


def ordered_samples(
    samples: Iterable[Mapping[str, Any]], measure: tuple[str, BoundCheck] | None
) -> list[Mapping[str, Any]]:
    """``samples`` worst first by ``measure`` (unmeasured last), or by index without one."""
    by_index = sorted(samples, key=lambda s: int(s["index"]))
    if measure is None:
        return by_index
    key, spec = measure

    def badness(s: Mapping[str, Any]) -> tuple[int, float]:
        v = (s.get("measures") or {}).get(key)
        if v is None:
            return (1, 0.0)
        return (0, -float(v) if spec.bound == "<=" else float(v))

    return sorted(by_index, key=badness)


def measure_words(sample: Mapping[str, Any], measure: tuple[str, BoundCheck] | None) -> str:
    """``shift 7.91 m`` for a caption; empty without a measure."""
    if measure is None:
        return ""
    key, spec = measure
    v = (sample.get("measures") or {}).get(key)
    short = key.removeprefix("sd_").removesuffix("_m").replace("_", " ")
    return f"{short} {spec.missing if v is None else spec.unit.value_format.format(v)}"


class Page:
    """The page of one verify.json document (:meth:`render`)."""

    def __init__(self, document: Mapping[str, Any], thumbs: Mapping[str, str] | None = None) -> None:
        """``thumbs``: figure path -> the thumbnail the page shows for it (:func:`write_thumbnails`)."""
        self.doc = document
        self.thumbs = dict(thumbs or {})
        self.checks = check_views(document)
        self.figures = set(document.get("figures") or [])
        self.samples: list[Mapping[str, Any]] = list(document.get("samples") or [])
        self.shown: set[str] = set()

    # --- pieces -------------------------------------------------------------------------------

    def img(self, path: str, caption: str, cls: str = "") -> str:
        """A picture (linked to itself, full size) with its caption."""
        self.shown.add(path)
        href, src = esc(path), esc(self.thumbs.get(path, path))
        return (
            f'<figure class="{cls}"><a href="{href}"><img src="{src}" alt="{esc(caption)}"></a>'
            f"<figcaption>{esc(caption)}</figcaption></figure>"
        )

    def city_samples(self, city: str) -> list[Mapping[str, Any]]:
        """The drawn samples of ``city``."""
        return [s for s in self.samples if s.get("city") == city]

    def city_measure(self, city: str) -> tuple[str, BoundCheck] | None:
        """The measure of the city's first failed per-sample check: its overlays are ordered by it."""
        return next((c.measure for c in self.checks if c.city == city and not c.passed and c.measure), None)

    def overlays(self, samples: Sequence[Mapping[str, Any]]) -> list[tuple[Mapping[str, Any], str]]:
        """(sample, its overlay PNG) of each of ``samples`` that has one, in their order."""
        return [(s, f) for s in samples for f in s["figures"] if f.startswith(OVERLAY_FOLDER)]

    def sample_caption(self, s: Mapping[str, Any], measure: tuple[str, BoundCheck] | None) -> str:
        """``sample 12 (token), shift 7.91 m``."""
        words = measure_words(s, measure)
        return f"sample {s['index']} ({str(s['sample_token'])[:16]})" + (f", {words}" if words else "")

    def check_pictures(self, check: CheckView) -> str:
        """The pictures that show a check, or a line saying why there is none."""
        advice = check.advice
        kind = advice.picture if advice is not None else ("samples" if check.city else "none")
        out: list[str] = []
        city = check.city
        if kind == "samples" and city is not None:
            measure = check.measure
            worst = self.overlays(ordered_samples(self.city_samples(city), measure))
            if worst:
                s, f = worst[0]
                lead = "the worst drawn sample" if measure else "a drawn sample"
                out.append(self.img(f, f"{lead}: {self.sample_caption(s, measure)}"))
        if kind in ("samples", "overview") and city is not None:
            for name, what in (
                (f"overview_{city}.png", "overview"),
                (f"local_field_{city}.png", "local field"),
            ):
                if name in self.figures and (kind == "overview" or what == "overview"):
                    out.append(self.img(name, f"{city}: {what}"))
        if kind == "cameras":
            sheets = [(s, f) for s in self.samples for f in s["figures"] if f.startswith(CAMERA_FOLDER)]
            out += [self.img(f, f"cameras of sample {s['index']} ({s['city']})") for s, f in sheets]
        if out:
            return '<div class="pictures">' + "".join(out) + "</div>"
        if kind == "none":
            why = "no figure shows this check: its measured value says what was found"
        elif not self.figures:
            why = "verify ran without figures (<code>--no-figures</code>), or the store could not be read"
        elif kind == "cameras":
            why = 'no camera sheet was drawn: the images could not be read (<a href="#cameras">cameras</a>)'
        else:
            why = "none was drawn (the store's sources, dataroot and align folder, were not found)"
        return f'<p class="nopicture">no picture: {why}</p>'

    # --- sections -----------------------------------------------------------------------------

    def head(self) -> str:
        """The title, the run, the verdict, the links to the sections."""
        d = self.doc
        failed = [c for c in self.checks if not c.passed]
        n = len(self.checks)
        verdict = (
            f'<div class="verdict pass">PASS: all {n} checks passed</div>'
            if d["passed"]
            else f'<div class="verdict fail">FAIL: {len(failed)} of {n} checks failed</div>'
        )
        meta = (
            f"store <code>{esc(d['store'])}</code> &middot; sdprep {esc(d['sdprep_version'])} &middot; "
            f"{esc(d['created'])} &middot; config hash <code>{esc(d['config_hash'][:12] or 'n/a')}</code> "
            f"&middot; metrics on {esc(d['metric_samples'])} sampled tiles"
        )
        links = ['<a href="#checks">all checks</a>']
        links += [f'<a href="#city-{slug(c)}">{esc(c)}</a>' for c in sorted(d.get("cities") or {})]
        if d.get("cameras") is not None:
            links.append('<a href="#cameras">cameras</a>')
        links += ['<a href="#integrity">integrity</a>', '<a href="verify.json">verify.json</a>']
        return (
            f'<header><h1>sdprep verify</h1><p class="meta">{meta}</p>{verdict}'
            '<p id="missing" hidden></p>'
            f"<nav>{''.join(links)}</nav></header>"
        )

    def failed_section(self) -> str:
        """One card per failed check: city, value, bound, advice, pictures (empty on a pass)."""
        failed = [c for c in self.checks if not c.passed]
        if not failed:
            return ""
        cards = []
        for c in failed:
            a = c.advice
            advice = (
                f"<dt>what it means</dt><dd>{inline(a.meaning)}</dd>"
                f"<dt>what to do</dt><dd>{inline(a.action)}</dd>"
                if a is not None
                else "<dt>advice</dt><dd>none recorded for this check (<code>sdprep.verify.advice</code>); "
                "the checks are described in the docs' verify page</dd>"
            )
            cards.append(
                f'<div class="card" data-check="{esc(c.name)}"><h3>{esc(c.base)}</h3><dl class="kv">'
                f"<dt>city</dt><dd>{esc(c.city or 'the whole store')}</dd>"
                f'<dt>measured</dt><dd class="value">{esc(c.value)}</dd>'
                f'<dt>bound</dt><dd class="bound">{esc(c.threshold)}</dd>{advice}</dl>'
                f"{self.check_pictures(c)}</div>"
            )
        return f'<section id="failed"><h2>Failed checks ({len(failed)})</h2>{"".join(cards)}</section>'

    def checks_section(self) -> str:
        """Every check in verify.json's order."""
        rows = "".join(
            f'<tr class="{"" if c.passed else "failed"}"><td>'
            f'<span class="tag {"ok" if c.passed else "fail"}">{"ok" if c.passed else "FAIL"}</span></td>'
            f"<td>{esc(c.base)}</td><td>{esc(c.city or '')}</td><td>{esc(c.value)}</td>"
            f"<td>{esc(c.threshold)}</td></tr>"
            for c in self.checks
        )
        return (
            '<section id="checks"><h2>Every check</h2><table><tr><th></th><th>check</th><th>city</th>'
            f"<th>measured</th><th>bound</th></tr>{rows}</table></section>"
        )

    def metrics_table(self, city_doc: Mapping[str, Any]) -> str:
        """The city's metrics: pooled, then one column per distance band."""
        pooled = city_doc.get("all") or {}
        bands = city_doc.get("bands") or {}
        head = "<tr><th>metric</th><th>all</th>" + "".join(f"<th>{esc(b)}</th>" for b in bands) + "</tr>"
        rows = "".join(
            f'<tr><td>{esc(k)}</td><td class="num">{esc(number(v))}</td>'
            + "".join(f'<td class="num">{esc(number((bands[b] or {}).get(k)))}</td>' for b in bands)
            + "</tr>"
            for k, v in pooled.items()
        )
        return f"<table>{head}{rows}</table>"

    def alignment_block(self, city_doc: Mapping[str, Any]) -> str:
        """The city's alignment record (as verify.json repeats it) and verify's shift estimates."""
        rec = city_doc.get("alignment")
        pooled = city_doc.get("all") or {}
        items: list[tuple[str, str]] = []
        if rec is None:
            items.append(("record", "none: the store holds no alignment record of this city"))
        else:
            for key, value in rec.items():
                items.append((key, self.record_value(key, value)))
        for label, key, what in (
            ("shift by the road centres", "sd_shift", "SD roads -> GT road centres"),
            ("shift by the road dividers", "divider_shift", "two-way SD roads -> HD road dividers"),
        ):
            xy = pooled.get(f"{key}_xy_m")
            if xy is not None:
                items.append(
                    (
                        label,
                        f"{what}: dx {xy[0]:+.2f} m, dy {xy[1]:+.2f} m (map frame; "
                        f"{pooled.get(f'{key}_pixels')} pixels), |shift| {number(pooled.get(f'{key}_m'))} m",
                    )
                )
        decision = city_doc.get("shift")
        if decision:
            by = str(decision["decided_by"]).replace("_", " ")
            items.append(("which shift decides", f"the {by}s: {decision['reason']}"))
        return '<dl class="kv">' + "".join(f"<dt>{esc(k)}</dt><dd>{esc(v)}</dd>" for k, v in items) + "</dl>"

    @staticmethod
    def record_value(key: str, value: Any) -> str:
        """A field of the record's summary in words (residuals, refinement, divider measure)."""
        if key == "divider_offset_m":
            if value is None:
                return "not measured (no HD road dividers)"
            return divider_line(DividerOffsets.from_dict(value))
        return words(value)

    def city_section(self, city: str, city_doc: Mapping[str, Any]) -> str:
        """Record, metrics, overview and local field, camera sheets, overlays of one city."""
        mine = [c for c in self.checks if c.city == city]
        bad = [c for c in mine if not c.passed]
        state = f"{len(bad)} of {len(mine)} checks failed" if bad else f"all {len(mine)} checks passed"
        parts = [f'<section id="city-{slug(city)}" class="city"><h2>{esc(city)}: {esc(state)}</h2>']
        parts.append("<h3>Alignment record</h3>" + self.alignment_block(city_doc))
        parts.append("<h3>Metrics (pooled and per distance band)</h3>" + self.metrics_table(city_doc))
        maps = [
            self.img(name, f"{city}: {what}", "wide")
            for name, what in (
                (
                    f"overview_{city}.png",
                    "OSM skeleton before (red) and after (blue) refinement over the HD road surface",
                ),
                (f"local_field_{city}.png", "the local correction field and the residual per cell"),
            )
            if name in self.figures
        ]
        if maps:
            parts.append("<h3>Overview</h3>" + "".join(maps))
        samples = self.city_samples(city)
        sheets = [
            self.img(f, f"cameras of sample {s['index']} ({str(s['sample_token'])[:16]})")
            for s in sorted(samples, key=lambda s: int(s["index"]))
            for f in s["figures"]
            if not f.startswith(OVERLAY_FOLDER)
        ]
        if sheets:
            parts.append('<h3>Camera sheets</h3><div class="pictures">' + "".join(sheets) + "</div>")
        measure = self.city_measure(city)
        overlays = self.overlays(ordered_samples(samples, measure))
        if overlays:
            order = (
                f"worst first by {measure[1].name}"
                if measure
                else "in store order (no per-sample check failed)"
            )
            parts.append(f"<h3>Sample overlays ({len(overlays)}, {esc(order)})</h3>")
            shown = overlays[:MAX_OVERLAYS]
            parts.append(
                '<div class="pictures">'
                + "".join(self.img(f, self.sample_caption(s, measure)) for s, f in shown)
                + "</div>"
            )
            rest = overlays[MAX_OVERLAYS:]
            if rest:
                self.shown.update(f for _, f in rest)
                rows = "".join(
                    f'<tr><td><a href="{esc(f)}">{esc(self.sample_caption(s, measure))}</a></td></tr>'
                    for s, f in rest
                )
                parts.append(f"<p>{len(rest)} more, as links:</p><table>{rows}</table>")
        parts.append("</section>")
        return "".join(parts)

    def cameras_section(self) -> str:
        """verify.json ``cameras`` (stores with cameras only)."""
        cams = self.doc.get("cameras")
        if cams is None:
            return ""
        return (
            '<section id="cameras"><h2>Cameras (the calibration the Dataset hands the model)</h2>'
            + self.kv(cams)
            + "</section>"
        )

    def integrity_section(self) -> str:
        """The whole-array findings, the thresholds, and links to figures no section showed."""
        integ = self.doc.get("integrity")
        body = (
            self.kv(integ)
            if integ is not None
            else "<p>not read: the store's manifest breaks its schema (the failed check above says where)</p>"
        )
        others = sorted(f for f in self.figures if f not in self.shown)
        extra = ""
        if others:
            extra = (
                "<h3>Other figures</h3><ul>"
                + "".join(f'<li><a href="{esc(f)}">{esc(f)}</a></li>' for f in others)
                + "</ul>"
            )
        th = self.doc.get("thresholds") or {}
        return (
            f'<section id="integrity"><h2>Integrity</h2>{body}'
            f"<h3>Thresholds of this run</h3>{self.kv(th)}{extra}</section>"
        )

    @staticmethod
    def kv(doc: Mapping[str, Any]) -> str:
        """A definition list of ``doc``'s fields in words."""
        return (
            '<dl class="kv">'
            + "".join(f"<dt>{esc(k)}</dt><dd>{esc(words(v))}</dd>" for k, v in doc.items())
            + "</dl>"
        )

    def render(self) -> str:
        """The whole page."""
        cities = self.doc.get("cities") or {}
        body = [self.head(), self.failed_section(), self.checks_section()]
        body += [self.city_section(c, cities[c]) for c in sorted(cities)]
        body += [self.cameras_section()]
        integrity = self.integrity_section()  # last: it lists the figures no section showed
        body.append(integrity)
        verdict = "PASS" if self.doc["passed"] else "FAIL"
        return (
            '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>sdprep verify: {verdict}: {esc(self.doc['store'])}</title>"
            f"<style>{CSS}</style></head>\n<body>\n{''.join(body)}\n<script>{SCRIPT}</script>\n</body></html>\n"
        )


def render_page(document: Mapping[str, Any], thumbs: Mapping[str, str] | None = None) -> str:
    """The HTML of the page of a verify.json ``document`` (``thumbs`` as :class:`Page` takes them)."""
    return Page(document, thumbs).render()


def write_thumbnails(out: Path, figures: Iterable[str]) -> dict[str, str]:
    """A JPEG thumbnail of each figure under ``out`` larger than :data:`THUMB_OVER_BYTES`.

    Returns figure -> thumbnail, both relative to ``out``; each written atomically. A figure that is
    missing or cannot be decoded gets none (the page shows the figure itself, or marks it missing).
    """
    made = {}
    for fig in figures:
        src = Path(out) / fig
        if not src.is_file() or src.stat().st_size <= THUMB_OVER_BYTES:
            continue
        img = cv2.imread(str(src), cv2.IMREAD_COLOR)
        if img is None:
            continue
        if img.shape[1] > THUMB_WIDTH_PX:
            h = round(img.shape[0] * THUMB_WIDTH_PX / img.shape[1])
            img = cv2.resize(img, (THUMB_WIDTH_PX, h), interpolation=cv2.INTER_AREA)
        ok, data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, THUMB_QUALITY])
        if not ok:
            continue
        rel = f"{THUMB_FOLDER}/{Path(fig).with_suffix('.jpg').as_posix()}"
        with atomic_path(Path(out) / rel) as tmp:
            tmp.write_bytes(data.tobytes())
        made[fig] = rel
    return made


def write_page(out: Path, document: Mapping[str, Any]) -> Path:
    """``out/index.html`` of ``document`` and its thumbnails, written atomically (the PNGs under ``out``)."""
    thumbs = write_thumbnails(Path(out), document.get("figures") or [])
    path = Path(out) / PAGE_NAME
    with atomic_path(path) as tmp:
        tmp.write_text(render_page(document, thumbs), encoding="utf-8")
    return path
