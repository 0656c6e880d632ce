"""verify's page (index.html): the verdict, each failed check with value, bound, picture and advice.

Two stores of the session's generated Boston world, built as docs/figures/make_verify_page_figures.py
builds the docs' screenshots: aligned with --refine (verify passes) and with the aligned skeleton
moved 8 m (verify fails). The page is read as written here; in headless Chromium (the DOM after its
load event, a screenshot) where Debian's ``chromium`` is installed, skipped with the reason where not.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest
from PIL import Image

from sdprep.schema import validate
from sdprep.store.location import StoreLocation
from sdprep.verify import report as report_module
from sdprep.verify.advice import ADVICE, advice_for
from sdprep.verify.checks import METRIC_CHECKS, RESIDUAL_CHECK, SHIFT_CHECKS, Check, Thresholds
from sdprep.verify.report import (
    MAX_OVERLAYS,
    THUMB_FOLDER,
    THUMB_OVER_BYTES,
    THUMB_WIDTH_PX,
    check_views,
    inline,
    render_page,
    write_page,
)
from sdprep.verify.run import report_document

pytestmark = pytest.mark.slow  # run first (tests/conftest.py)
FIGURE = Path(__file__).resolve().parents[2] / "docs" / "figures" / "make_verify_page_figures.py"


def _figure_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_verify_page_figures", FIGURE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


SCRIPT = _figure_script()


@pytest.fixture(scope="module")
def pages(boston_world, tmp_path_factory):
    """(verify folder, verify.json) of the aligned store and of the one moved 8 m."""
    work = tmp_path_factory.mktemp("page")
    passing, failing = SCRIPT.passing_and_failing(boston_world, work, samples=4, shard_size=8)
    return {
        name: (folder, json.loads((folder / "verify.json").read_text()))
        for name, folder in (("pass", passing), ("fail", failing))
    }


class Dom(HTMLParser):
    """The page's images and, per failed-check card (``data-check``), the images inside it."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str | None]] = []
        self.cards: dict[str, list[dict[str, str | None]]] = {}
        self.body: dict[str, str | None] = {}
        self._stack: list[str | None] = []  # per open div: the card's check name, or None
        self.text = ""

    def handle_data(self, data):
        self.text += data

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "body":
            self.body = a
        if tag == "div":
            self._stack.append(a.get("data-check"))
        if tag == "img":
            self.images.append(a)
            card = next((c for c in reversed(self._stack) if c is not None), None)
            if card is not None:
                self.cards[card].append(a)
        if tag == "div" and a.get("data-check") is not None:
            self.cards[str(a["data-check"])] = []

    def handle_endtag(self, tag):
        if tag == "div" and self._stack:
            self._stack.pop()


def parse(text: str) -> Dom:
    dom = Dom()
    dom.feed(text)
    return dom


def failed_names(doc):
    return [c["name"] for c in doc["checks"] if not c["passed"]]


def test_the_aligned_store_passes_the_moved_one_fails_on_the_shift(pages):
    _, good = pages["pass"]
    _, bad = pages["fail"]
    assert good["passed"] and not bad["passed"]
    # the estimate that decides names the check (the HD road dividers where they are measured)
    assert any(n.startswith("boston-seaport: consistent shift of the SD roads") for n in failed_names(bad))
    tx, ty = bad["cities"]["boston-seaport"]["all"]["sd_shift_xy_m"]
    assert tx == pytest.approx(-8.0, abs=1.0) and abs(ty) < 1.0  # back along the 8 m east move


@pytest.mark.parametrize("which", ["pass", "fail"])
def test_the_page_shows_verdict_checks_and_cities_and_references_nothing_outside(pages, which):
    folder, doc = pages[which]
    validate("verify", doc)
    text = (folder / "index.html").read_text()
    assert "http" not in text.lower()  # no external reference: no URL of any kind
    assert re.search(r"""(src|href)=["']?(/|file:|data:|\w+://)""", text) is None  # only paths beside it
    assert ("PASS: all" in text) == doc["passed"] and ("FAIL: " in text) != doc["passed"]
    for city in doc["cities"]:
        assert f'id="city-{city}"' in text
    dom = parse(text)
    # each picture links its figure; it shows the figure or, for a large one, its JPEG thumbnail
    pairs = re.findall(r'<a href="([^"]+)"><img src="([^"]+)"', text)
    assert pairs and len(pairs) == len(dom.images)
    for href, src in pairs:
        assert href in doc["figures"] and (folder / src).is_file()
        assert src in (href, f"{THUMB_FOLDER}/{Path(href).with_suffix('.jpg').as_posix()}")
    for sample in doc["samples"]:  # every drawn sample's overlay and camera sheet is on the page
        assert set(sample["figures"]) <= {href for href, _ in pairs}
    weight = len(text.encode()) + sum((folder / src).stat().st_size for src in {s for _, s in pairs})
    assert weight < 5_000_000
    for c in check_views(doc):  # every check of verify.json, in the table of all checks
        assert f"<td>{report_module.esc(c.base)}</td>" in text


def test_each_failed_check_is_listed_with_value_bound_picture_and_advice(pages):
    folder, doc = pages["fail"]
    text = (folder / "index.html").read_text()
    dom = parse(text)
    assert set(dom.cards) == set(failed_names(doc)) and dom.cards
    for c in check_views(doc):
        if c.passed:
            continue
        card = text.split(f'data-check="{report_module.esc(c.name)}"', 1)[1].split('<div class="card"', 1)[0]
        assert f'<dd class="value">{report_module.esc(c.value)}</dd>' in card
        assert f'<dd class="bound">{report_module.esc(c.threshold)}</dd>' in card
        assert c.city == "boston-seaport" and "<dd>boston-seaport</dd>" in card
        advice = advice_for(c.base)
        assert advice is not None and inline(advice.meaning) in card and inline(advice.action) in card
        assert dom.cards[c.name], c.name  # its picture
        assert any(str(img["src"]).startswith("samples/") for img in dom.cards[c.name])


def test_overlays_are_ordered_worst_first_by_the_measure_that_failed(pages):
    folder, doc = pages["fail"]
    text = (folder / "index.html").read_text()
    city = text.split('id="city-boston-seaport"', 1)[1]
    shown = [int(m) for m in re.findall(r'src="samples/sample_(\d+)\.png"', city)]
    first_failed, bound = next(
        (key, spec.bound)
        for key, spec in (*SHIFT_CHECKS.values(), *METRIC_CHECKS)
        if f"boston-seaport: {spec.name}" in failed_names(doc)
    )
    value = {
        s["index"]: s["measures"][first_failed]
        for s in doc["samples"]
        if any(f.startswith("samples/") for f in s["figures"])
    }
    assert sorted(shown) == sorted(value)
    measured = [value[i] for i in shown if value[i] is not None]
    assert [value[i] for i in shown] == [*measured, *[None] * (len(shown) - len(measured))]  # unmeasured last
    assert measured == sorted(measured, reverse=bound == "<=")  # a "<=" bound: the largest first
    # the failed card shows the worst of them
    card = text.split('data-check="boston-seaport: consistent shift', 1)[1].split('<div class="card"', 1)[0]
    worst = shown[0]
    assert f'src="samples/sample_{worst:06d}.png"' in card


def test_every_check_verify_makes_has_its_advice(pages):
    names = {spec.name for _, spec in METRIC_CHECKS} | {RESIDUAL_CHECK.name}
    for _, doc in pages.values():
        names |= {c.base for c in check_views(doc)}
    missing = sorted(n for n in names if advice_for(n) is None)
    assert not missing, f"add a row to sdprep.verify.advice.ADVICE for {missing}"
    assert len({n for a in ADVICE for n in a.checks}) == sum(len(a.checks) for a in ADVICE)  # one row each


def test_a_check_the_page_does_not_know_is_still_listed(pages):
    _, doc = pages["fail"]
    doc = copy.deepcopy(doc)
    doc["checks"].append(
        {"name": "boston-seaport: a new check", "passed": False, "value": "3.00 m", "threshold": "<= 1 m"}
    )
    text = render_page(doc)
    card = text.split('data-check="boston-seaport: a new check"', 1)[1].split('<div class="card"', 1)[0]
    assert '<dd class="value">3.00 m</dd>' in card and '<dd class="bound">&lt;= 1 m</dd>' in card
    assert "none recorded for this check" in card and 'src="overview_boston-seaport.png"' in card


def test_without_figures_each_failed_card_says_why_it_has_no_picture(pages):
    _, doc = pages["fail"]
    doc = {**copy.deepcopy(doc), "figures": []}
    del doc["samples"]
    dom = parse(render_page(doc))
    assert set(dom.cards) == set(failed_names(doc)) and not dom.images
    assert dom.text.count("no picture: verify ran without figures (--no-figures)") == len(dom.cards)


def test_a_thousand_drawn_samples_stay_far_below_5_mb(pages):
    folder, doc = pages["fail"]
    doc = copy.deepcopy(doc)
    template = doc["samples"][0]
    rng = np.random.default_rng(0)
    doc["samples"] = []
    for i in range(1000):
        sample = copy.deepcopy(template)
        sample["index"] = i
        sample["sample_token"] = f"{i:032x}"
        sample["figures"] = [f"samples/sample_{i:06d}.png"]
        sample["measures"]["sd_shift_m"] = float(rng.uniform(0, 10))
        doc["samples"].append(sample)
    doc["figures"] = [*doc["figures"], *(s["figures"][0] for s in doc["samples"])]
    text = render_page(doc)
    assert len(text.encode()) < 1_000_000  # measured: docs/verify.md, "The page"
    overlays = re.findall(r'<img src="samples/', text)
    failed_cards = sum(not c["passed"] for c in doc["checks"])
    assert len(overlays) <= MAX_OVERLAYS + failed_cards  # the rest are links
    assert all(f'href="samples/sample_{i:06d}.png"' in text for i in range(1000))


def test_large_pictures_are_shown_as_thumbnails_linked_to_the_full_png(pages):
    folder, doc = pages["fail"]
    text = (folder / "index.html").read_text()
    sheets = [f for f in doc["figures"] if f.startswith("cameras/")]
    assert sheets and all((folder / f).stat().st_size > THUMB_OVER_BYTES for f in sheets)
    for fig in sheets:
        thumb = f"{THUMB_FOLDER}/{Path(fig).with_suffix('.jpg').as_posix()}"
        assert f'<a href="{fig}"><img src="{thumb}"' in text
        small = cv2.imread(str(folder / thumb))
        full = cv2.imread(str(folder / fig))
        assert small.shape[1] == min(THUMB_WIDTH_PX, full.shape[1])
        assert abs(small.shape[0] / small.shape[1] - full.shape[0] / full.shape[1]) < 0.01
        assert (folder / thumb).stat().st_size < (folder / fig).stat().st_size / 3


def test_an_unreadable_manifest_gets_a_page_with_its_one_failed_check(tmp_path):
    failed = Check("manifest schema", False, "at shard_size: expected minimum 1, found 0", "the schema")
    doc = report_document(StoreLocation.parse(tmp_path / "s.zarr"), Thresholds(), [failed])
    page = write_page(tmp_path, doc)
    text = page.read_text()
    assert "FAIL: 1 of 1 checks failed" in text and 'data-check="manifest schema"' in text
    assert "rasterize again" in text  # its advice
    assert "no picture: no figure shows this check" in text


def test_the_page_is_replaced_whole_or_not_at_all(pages, tmp_path, monkeypatch):
    folder, doc = pages["fail"]
    page = write_page(tmp_path, doc)
    before = page.read_text()

    def torn(self, data, *args, **kwargs):
        Path.write_bytes(self, data[:100].encode())
        raise OSError("disk full")

    monkeypatch.setattr(Path, "write_text", torn)
    changed = {**doc, "passed": True}
    with pytest.raises(OSError, match="disk full"):
        write_page(tmp_path, changed)
    assert page.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["index.html"]


# --- in a browser ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if SCRIPT.chromium() is None:
        pytest.skip(
            "chromium is not installed (Debian / Ubuntu: apt-get install chromium; .ci/run installs it)"
        )
    return SCRIPT


@pytest.mark.parametrize("which", ["pass", "fail"])
def test_in_chromium_every_image_loads_and_every_failed_check_has_its_picture(
    browser, pages, which, tmp_path
):
    folder, doc = pages[which]
    dom = parse(browser.dump_dom(folder / "index.html"))
    assert dom.body.get("data-images-missing") == "0" and dom.images
    assert dom.body.get("data-images") == str(len(dom.images))
    assert all(img.get("data-loaded") == "yes" for img in dom.images)
    assert set(dom.cards) == set(failed_names(doc))
    for name in failed_names(doc):
        assert dom.cards[name] and all(img.get("data-loaded") == "yes" for img in dom.cards[name]), name
    shot = browser.screenshot(folder / "index.html", tmp_path / f"{which}.png", 1280, 900)
    rgb = np.asarray(Image.open(shot).convert("RGB"))
    assert rgb.shape == (900, 1280, 3)
    # the verdict's banner near the top: the page's green (#1a7f37) on a pass, its red (#c62828) on a failure
    banner = (0x1A, 0x7F, 0x37) if doc["passed"] else (0xC6, 0x28, 0x28)
    top = rgb[:200].reshape(-1, 3).astype(int)
    assert (np.abs(top - banner).sum(axis=1) < 12).sum() > 20_000


def test_in_chromium_a_missing_picture_is_marked_and_said(browser, pages, tmp_path):
    folder, _ = pages["fail"]
    copy_dir = tmp_path / "v"
    shutil.copytree(folder, copy_dir)
    victim = next((copy_dir / "samples").glob("*.png"))
    victim.unlink()
    dom = parse(browser.dump_dom(copy_dir / "index.html"))
    lost = [img for img in dom.images if img.get("data-loaded") == "no"]
    assert lost and all(str(img["src"]).endswith(victim.name) for img in lost)
    assert dom.body.get("data-images-missing") == str(len(lost))
    assert f"{len(lost)} of {len(dom.images)} pictures did not load" in dom.text


def test_advice_markup_becomes_code_and_docs_paths():
    """The advice's backticks and its links to docs pages read on the page, no markdown left."""
    got = inline("run `align --refine`; see [verify.md](verify.md#which-shift-decides) <now>")
    assert got == (
        "run <code>align --refine</code>; see <code>docs/verify.md#which-shift-decides</code> &lt;now&gt;"
    )
    for advice in ADVICE:
        rendered = inline(advice.meaning) + inline(advice.action)
        assert "](" not in rendered and "`" not in rendered
