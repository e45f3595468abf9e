"""The HTML report's page, parsed: contents, heading levels, coloured verdicts, the run's facts and
its figures (PNG, SVG, PDF by its preview) -- on small blocks, without running the experiments
(the end-to-end run is in test_reproduce_cli.py)."""

import base64
import os
import subprocess
from html.parser import HTMLParser

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from vssea import report  # noqa: E402
from vssea.figures import save_figure  # noqa: E402
from vssea.report import Claim  # noqa: E402


class Page(HTMLParser):
    """Headings (level, id, text), links, images, the meta list, the contents and the verdict cells."""

    def __init__(self):
        super().__init__()
        self.headings, self.links, self.images, self.cells, self.meta = [], [], [], [], {}
        self.contents_links, self.ids = [], []
        self._stack, self._text, self._cls, self._dt, self._in_nav = [], "", None, None, False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "nav":
            self._in_nav = True
        if a.get("id") and not self._in_nav:
            self.ids.append(a["id"])
        if tag in ("h1", "h2", "h3", "h4", "h5", "h6", "td", "dt", "dd"):
            self._stack.append((tag, a.get("id"), a.get("class")))
            self._text = ""
        elif tag == "a":
            (self.contents_links if self._in_nav else self.links).append(a.get("href"))
        elif tag == "img":
            self.images.append((a.get("alt"), a.get("src", "")))

    def handle_endtag(self, tag):
        if tag == "nav":
            self._in_nav = False
        if self._stack and self._stack[-1][0] == tag:
            _, ident, cls = self._stack.pop()
            text = self._text.strip()
            if tag.startswith("h"):
                self.headings.append((int(tag[1]), ident, text))
            elif tag == "td":
                self.cells.append((cls, text))
            elif tag == "dt":
                self._dt = text
            elif tag == "dd":
                self.meta[self._dt] = text

    def handle_data(self, data):
        if self._stack:
            self._text += data


@pytest.fixture
def page(tmp_path):
    figs = {}
    previews = {}
    for fmt in ("png", "svg", "pdf"):
        fig, ax = plt.subplots()
        ax.plot([0, 1], [1, 0])
        figs[fmt] = save_figure(fig, tmp_path / f"fig9_{fmt}", fmt, 60, previews)
    claims = [Claim("a-holds", "Fig. 9", "p", "o", True), Claim("b-fails", "Fig. 10", "p", "o", False, "why not")]
    meta = {"generated": "2026-01-01T00:00:00+00:00", "vssea version": "9.9", "commit": report._commit(), "run time": "12 s"}
    blocks = [
        ("h1", "Title"),
        ("meta", meta),
        ("p", "intro **bold**"),
        ("h2", "Claims"),
        ("table", report._claims_table(claims)),
        ("h2", "Figures"),
        ("h3", "Vector"),
        *[("figure", p, "caption") for p in figs.values()],
        ("h2", "Claims"),  # a repeated title gets its own id
    ]
    text = report._html(blocks, "t", previews)
    p = Page()
    p.feed(text)
    return p, figs, previews


def test_headings_run_without_a_gap_and_contents_link_each(page):
    p, _, _ = page
    levels = [lv for lv, _, _ in p.headings]
    assert levels[0] == 1 and levels.count(1) == 1
    assert all(b - a <= 1 for a, b in zip(levels, levels[1:], strict=False)), levels
    heads = [i for lv, i, _ in p.headings if lv >= 2 and i != "contents"]
    assert len(set(heads)) == len(heads) == 4  # Claims, Figures, Vector, Claims again
    # The contents link every section, subsection, table and figure, in the page's order.
    assert len(set(p.ids)) == len(p.ids) == 4 + 1 + 3
    assert set(heads) < set(p.ids) and "claims-of-section-iv" in p.ids and "caption" in p.ids
    assert p.contents_links == [f"#{i}" for i in p.ids]


def test_verdicts_are_coloured(page):
    p, _, _ = page
    verdicts = [(cls, text) for cls, text in p.cells if cls]
    assert verdicts == [("verdict-yes", "yes"), ("verdict-no", "no")]
    assert "td.verdict-no{background:#f9d6d5" in report._CSS and "td.verdict-yes{background:#dcefdc" in report._CSS


def test_the_run_facts_are_on_the_page(page):
    p, _, _ = page
    assert p.meta["vssea version"] == "9.9" and p.meta["run time"] == "12 s" and p.meta["generated"].startswith("2026")
    here = os.path.dirname(os.path.realpath(report.__file__))
    head = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=here)
    top = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True, cwd=here)
    # A commit is recorded only when vssea runs from its own checkout (python/vssea of the repository),
    # not from a wheel installed in a folder that happens to lie inside one (CI's .venv in the clone).
    from_checkout = top.returncode == 0 and os.path.realpath(os.path.join(top.stdout.strip(), "python", "vssea")) == here
    if from_checkout:
        assert p.meta["commit"].startswith(head.stdout.strip())
    else:
        assert p.meta["commit"].startswith("not recorded")


def test_figures_embedded_in_each_format(page):
    p, figs, previews = page
    src = dict(p.images)
    for fmt, path in figs.items():
        name = path.rsplit("/", 1)[1]
        assert name in p.links
        mime, data = src[name].split(",", 1)
        payload = base64.b64decode(data)
        if fmt == "pdf":
            assert mime == "data:image/png;base64" and payload == previews[path]
        else:
            assert mime == f"data:image/{'svg+xml' if fmt == 'svg' else 'png'};base64"
            with open(path, "rb") as f:
                assert payload == f.read()
