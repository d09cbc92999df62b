"""Small helpers to write Markdown reports and their HTML twin."""

from __future__ import annotations

from html import escape
from pathlib import Path

import markdown
import pandas as pd

from .._io import atomic_write_text

CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; line-height: 1.45; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
img { max-width: 100%; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""


def table_md(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """A pandas table as GitHub Markdown (via tabulate); missing values (NaN) show as a dash."""
    cells = df.astype(object).where(df.notna(), None)  # tabulate prints None as ``missingval``
    return cells.to_markdown(index=False, floatfmt=floatfmt, missingval="–")


def markdown_to_html(markdown_text: str) -> str:
    """The HTML of a report's Markdown, with any raw HTML in it shown as text, never run.

    Reports quote what users typed (file names, folder names, scenario and setting names): a file
    called ``<img src=x onerror=...>.csv`` must print as that name.  Python-Markdown passes raw HTML
    through, so its two raw-HTML readers are switched off and the ``<`` and ``&`` they would have kept
    are escaped like any other text.
    """
    md = markdown.Markdown(extensions=["tables", "fenced_code"])
    md.preprocessors.deregister("html_block")
    md.inlinePatterns.deregister("html")
    md.inlinePatterns.deregister("entity")
    return md.convert(markdown_text)


def write_report(markdown_text: str, md_path: Path, html_path: Path, title: str) -> None:
    """Write the Markdown and its HTML rendering, each atomically (user text escaped in both the body
    and the title)."""
    atomic_write_text(md_path, markdown_text)
    body = markdown_to_html(markdown_text)
    html = (f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{escape(title)}</title><style>{CSS}</style>"
            f"</head>\n<body>\n{body}\n</body></html>\n")
    atomic_write_text(html_path, html)


def save_figure(fig, path: Path) -> None:  # type: ignore[no-untyped-def]
    """Save a matplotlib figure as PNG atomically."""
    import io

    from .._io import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(path, buf.getvalue())
