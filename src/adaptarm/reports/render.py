"""Writing a report: its Markdown and the HTML twin (contents, equations, interactive figures).

The Markdown is the report as GitHub shows it: figures are PNG files, equations are LaTeX between ``$``
(inline) or ``$$`` (display).  The HTML is the same text rendered offline, with

* a table of contents whose links are the headings' anchors (:func:`toc_markdown`, GitHub's anchor rule,
  which the HTML's heading ids follow too);
* equations as MathML, converted here by latex2mathml: every current browser draws MathML itself, so
  the page needs no MathJax or KaTeX script and no network (``math=True``; only for the text a report
  writes itself, never for user text);
* in place of a PNG that has one, its interactive twin (:mod:`.interactive`), loaded when it scrolls into
  view; the PNG stays where JavaScript is off.

User text (file and folder names, settings) is escaped in both: raw HTML in the Markdown prints as text.
"""

from __future__ import annotations

import re
import subprocess
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from datetime import UTC, datetime
from html import escape
from pathlib import Path

import markdown
import pandas as pd
from markdown.extensions import Extension
from markdown.inlinepatterns import InlineProcessor
from markdown.treeprocessors import Treeprocessor
from markdown.util import AtomicString

from .._io import atomic_write_text

CSS = """
body { font-family: system-ui, sans-serif; max-width: 1280px; margin: 2em auto; padding: 0 1em; line-height: 1.45; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
img { max-width: 100%; }
code { background: #f4f4f4; padding: 0 0.2em; }
math[display="block"] { margin: 0.6em 0; }
.toc ul { list-style: none; padding-left: 1.2em; } .toc > ul { padding-left: 0; }
.interactive.loaded > img { display: none; }
.interactive .plot { width: 100%; }
"""

# Loads an interactive figure's data file (which calls adaptarmFigure) when its box nears the viewport.
LOADER = """
function adaptarmFigure(script, fig) {
  var box = document.getElementById(script.dataset.target);
  Plotly.newPlot(box.querySelector('.plot'), fig.data, fig.layout, {responsive: true, displaylogo: false})
    .then(function () { box.classList.add('loaded'); });
}
document.addEventListener('DOMContentLoaded', function () {
  if (!window.Plotly || !window.IntersectionObserver) { return; }  /* no plotly.js: the PNGs stay */
  var seen = new IntersectionObserver(function (entries) {
    entries.forEach(function (entry) {
      if (!entry.isIntersecting) { return; }
      seen.unobserve(entry.target);
      var s = document.createElement('script');
      s.src = entry.target.dataset.src; s.dataset.target = entry.target.id;
      document.body.appendChild(s);
    });
  }, {rootMargin: '800px'});
  document.querySelectorAll('.interactive').forEach(function (box) { seen.observe(box); });
});
"""

MATHML_TAGS = frozenset("""math mrow mi mn mo ms mtext mspace msub msup msubsup mfrac msqrt mroot mover munder
munderover mtable mtr mtd mstyle mpadded mphantom menclose merror semantics annotation mmultiscripts mprescripts
none""".split())
MATHML_ATTRIBUTES = frozenset("""display mathvariant stretchy fence separator lspace rspace accent accentunder
width height depth linethickness columnalign rowalign columnspacing rowspacing movablelimits largeop symmetric
minsize maxsize form notation scriptlevel displaystyle encoding""".split())
MATHML_NS = "{http://www.w3.org/1998/Math/MathML}"


def table_md(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """A pandas table as GitHub Markdown (via tabulate); missing values (NaN) show as a dash."""
    cells = df.astype(object).where(df.notna(), None)  # tabulate prints None as ``missingval``
    return cells.to_markdown(index=False, floatfmt=floatfmt, missingval="–")


# -- contents ---------------------------------------------------------------------------------------------

def heading_slug(text: str, separator: str = "-") -> str:
    """A heading's anchor as GitHub makes it: lower case, punctuation dropped, spaces to ``-``
    (``"Table 5.1: 40 % overdrive"`` -> ``"table-51-40--overdrive"``)."""
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", separator)


def _heading_text(raw: str) -> str:
    """A Markdown heading's text as it shows: code spans, emphasis and link targets removed."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", raw)
    return text.replace("`", "").replace("**", "").strip()


def toc_markdown(markdown_text: str, depth: int = 3, title: str = "Contents") -> str:
    """A table of contents of the headings of levels 1 to ``depth`` of ``markdown_text`` (a nested list of
    links to the headings' anchors), headed ``## title``; fenced code is not read for headings."""
    lines, fenced, seen = [f"## {title}", ""], False, {heading_slug(title): 1}
    for line in markdown_text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        match = None if fenced else re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
        if not match or len(match.group(1)) > depth:
            continue
        text = _heading_text(match.group(2))
        slug = heading_slug(text)
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchor = slug if count == 0 else f"{slug}-{count}"  # GitHub's suffix for a repeated heading
        shown = text.replace("[", r"\[").replace("]", r"\]")
        lines.append(f"{'  ' * (len(match.group(1)) - 1)}- [{shown}](#{anchor})")
    return "\n".join(lines) + "\n"


class _GithubIds(Treeprocessor):
    """Heading ids by GitHub's rule, repeated headings suffixed ``-1``, ``-2`` as GitHub does (so the
    contents' links work in both the Markdown and the HTML)."""

    def run(self, root: ET.Element) -> None:
        seen: dict[str, int] = {}
        for el in root.iter():
            if el.tag in ("h1", "h2", "h3", "h4", "h5", "h6"):
                slug = heading_slug("".join(el.itertext()))
                count = seen.get(slug, 0)
                seen[slug] = count + 1
                el.set("id", slug if count == 0 else f"{slug}-{count}")


# -- equations --------------------------------------------------------------------------------------------

def _clean_mathml(el: ET.Element) -> ET.Element:
    """``el`` without its namespace, with only MathML elements and presentation attributes (ValueError
    for anything else), every text atomic so that no Markdown pattern runs inside an equation."""
    tag = el.tag.removeprefix(MATHML_NS)
    if tag not in MATHML_TAGS:
        raise ValueError(f"unexpected element {tag!r} in an equation")
    out = ET.Element(tag, {k: v for k, v in el.attrib.items() if k in MATHML_ATTRIBUTES})
    if tag == "math":
        out.set("xmlns", MATHML_NS.strip("{}"))
    out.text = AtomicString(el.text) if el.text else None
    for child in el:
        clean = _clean_mathml(child)
        clean.tail = AtomicString(child.tail) if child.tail else None
        out.append(clean)
    return out


def latex_to_mathml(latex: str, display: bool = False) -> ET.Element:
    """The MathML element of a LaTeX equation (``ValueError`` if latex2mathml cannot read it)."""
    from latex2mathml.converter import convert

    try:
        return _clean_mathml(ET.fromstring(convert(latex, display="block" if display else "inline")))
    except ET.ParseError as exc:
        raise ValueError(f"cannot convert {latex!r}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - latex2mathml's own exceptions for LaTeX it cannot read
        raise ValueError(f"cannot convert {latex!r}: {type(exc).__name__}: {exc}") from None


class _Math(InlineProcessor):
    """``$$...$$`` (display) and ``$...$`` (inline) to MathML; an equation that does not convert stays
    as its LaTeX in a code span."""

    def __init__(self, pattern: str, display: bool) -> None:
        super().__init__(pattern)
        self.display = display

    def handleMatch(self, m: re.Match[str], data: str) -> tuple[ET.Element, int, int]:  # type: ignore[override]
        latex = m.group(1).strip()
        try:
            el = latex_to_mathml(latex, self.display)
        except ValueError:
            el = ET.Element("code")
            el.text = AtomicString(m.group(0))
        return el, m.start(0), m.end(0)


class _MathExtension(Extension):
    def extendMarkdown(self, md: markdown.Markdown) -> None:  # noqa: N802 - Python-Markdown's name
        # after code spans (190: a $ in code stays a $), before escapes and emphasis (q_d is no emphasis)
        md.inlinePatterns.register(_Math(r"\$\$(.+?)\$\$", True), "math_display", 186)
        md.inlinePatterns.register(_Math(r"(?<![\\$\w])\$(?![\s$])([^$\n]+?)(?<!\s)\$(?![\w$])", False), "math_inline", 185)


# -- interactive figures ------------------------------------------------------------------------------------

class _Interactive(Treeprocessor):
    """A paragraph holding only an image that has an interactive twin becomes the twin's box (the image
    kept inside it, hidden once the interactive figure is drawn)."""

    def __init__(self, md: markdown.Markdown, figures: Mapping[str, str]) -> None:
        super().__init__(md)
        self.figures = figures

    def run(self, root: ET.Element) -> None:
        count = 0
        for p in root.iter("p"):
            children = list(p)
            if len(children) != 1 or children[0].tag != "img" or (p.text or "").strip() or (children[0].tail or "").strip():
                continue
            script = self.figures.get(children[0].get("src", ""))
            if script is None:
                continue
            count += 1
            p.tag = "div"
            p.attrib.update({"class": "interactive", "id": f"interactive-{count}", "data-src": script})
            p.insert(0, ET.Element("div", {"class": "plot"}))


def markdown_to_html(markdown_text: str, *, math: bool = False, interactive: Mapping[str, str] | None = None) -> str:
    """The HTML of a report's Markdown, with any raw HTML in it shown as text, never run.

    Reports quote what users typed (file names, folder names, scenario and setting names): a file
    called ``<img src=x onerror=...>.csv`` must print as that name.  Python-Markdown passes raw HTML
    through, so its two raw-HTML readers are switched off and the ``<`` and ``&`` they would have kept
    are escaped like any other text.

    Parameters
    ----------
    markdown_text : str
        The report.
    math : bool
        Render ``$...$`` and ``$$...$$`` as MathML (the report's own equations; leave off for text that
        quotes users, where a ``$`` is a ``$``).
    interactive : mapping, optional
        PNG path (as the Markdown links it) -> path of its interactive figure's script file.
    """
    md = markdown.Markdown(extensions=["tables", "fenced_code", *([_MathExtension()] if math else [])])
    md.preprocessors.deregister("html_block")
    md.inlinePatterns.deregister("html")
    md.inlinePatterns.deregister("entity")
    md.treeprocessors.register(_GithubIds(md), "github_ids", 5)
    if interactive:
        md.treeprocessors.register(_Interactive(md, interactive), "interactive", 4)
    return md.convert(markdown_text)


# -- the run's identity -------------------------------------------------------------------------------------

def source_commit() -> str:
    """The git commit adaptarm runs from (``abc123def456``, ``+ local changes`` when its tracked files
    differ from it), or ``unknown`` (an installed package, no git, any failure).

    Only a checkout that holds this very package counts: an adaptarm installed into some other
    repository's virtual environment has no commit of its own.
    """
    import adaptarm

    package = Path(adaptarm.__file__).resolve().parent

    def git(*args: str) -> str:
        done = subprocess.run(["git", "-C", str(package), *args], capture_output=True, text=True, timeout=10, check=True)
        return done.stdout.strip()

    try:
        top = Path(git("rev-parse", "--show-toplevel")).resolve()
        if package not in (top / "src" / "adaptarm", top / "adaptarm"):
            return "unknown"
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError, ValueError):
        return "unknown"
    return commit + (" + local changes" if dirty else "") if commit else "unknown"


def run_header(now: datetime | None = None) -> str:
    """The line under a report's title: adaptarm version, git commit (or ``unknown``), date of the run."""
    from .. import __version__

    stamp = (now or datetime.now(UTC)).astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"adaptarm {__version__}, commit {source_commit()}, run on {stamp}."


def with_contents(md: str, now: datetime | None = None) -> str:
    """A report's Markdown with the run's identity (:func:`run_header`) under its title (its first line)
    and a table of contents of the rest after it."""
    title, _, body = md.partition("\n")
    return "\n".join([title, "", run_header(now), "", toc_markdown(body), body])


def write_report(markdown_text: str, md_path: Path, html_path: Path, title: str, *, math: bool = False,
                 interactive: Mapping[str, str] | None = None, scripts: tuple[str, ...] = ()) -> None:
    """Write the Markdown and its HTML rendering, each atomically (user text escaped in both the body
    and the title).

    Parameters
    ----------
    markdown_text : str
        The report.
    md_path, html_path : Path
        Where to write it.
    title : str
        The HTML page's title.
    math, interactive
        See :func:`markdown_to_html`.
    scripts : tuple of str
        Script files the page loads first (``plotly.min.js``, beside the report), by relative path.
    """
    atomic_write_text(md_path, markdown_text)
    body = markdown_to_html(markdown_text, math=math, interactive=interactive)
    head = "".join(f"<script src='{escape(s)}'></script>" for s in scripts)
    if interactive:
        head += f"<script>{LOADER}</script>"
    html = (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{escape(title)}</title><style>{CSS}</style>"
            f"{head}</head>\n<body>\n{body}\n</body></html>\n")
    atomic_write_text(html_path, html)


def figure_png(fig) -> bytes:  # type: ignore[no-untyped-def]
    """A matplotlib figure as PNG bytes (110 dpi)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return buf.getvalue()


def save_figure(fig, path: Path) -> None:  # type: ignore[no-untyped-def]
    """Save a matplotlib figure as PNG atomically."""
    from .._io import atomic_write_bytes

    atomic_write_bytes(path, figure_png(fig))
