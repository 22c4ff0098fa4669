"""A report as a list of blocks, written both as Markdown and as one self-contained HTML
page (figures embedded as data URIs, no network)."""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path

from biris._format import format_value


@dataclass
class Heading:
    """A heading.

    Attributes:
      text: its text (code spans and bold kept).
      level: 1 for the title, 2 for a section, 3 for a subsection.
    """

    text: str
    level: int = 2


@dataclass
class Para:
    """A paragraph.

    Attributes:
      text: its text: `code`, **bold** and links to the report's headings, [text](#anchor).
    """

    text: str


@dataclass
class Table:
    """A table.

    Attributes:
      rows: the rows, dicts of equal keys (the header); strings shown as they are.
      bold: (row index, key) pairs to set in bold.
      digits: the digits of a float (``biris._format.format_value``).
    """

    rows: list[dict]
    bold: set = field(default_factory=set)
    digits: int = 3


@dataclass
class Figure:
    """A figure.

    Attributes:
      path: a PNG file, referenced relative to the report folder in Markdown and embedded
        in the HTML page.
      caption: its caption.
    """

    path: Path
    caption: str


@dataclass
class Contents:
    """A table of contents: a link to every heading of ``level`` in the report.

    Attributes:
      level: the level of the headings listed.
    """

    level: int = 2


Block = Heading | Para | Table | Figure | Contents
"""One piece of a report: a heading, a paragraph, a table, a figure or the table of contents."""


def anchor(text: str) -> str:
    """The anchor of a heading as GitHub makes it (lower case, spaces to hyphens, other
    punctuation dropped), so that ``#anchor`` links work on GitHub and in the HTML page.

    Args:
      text: the heading's text.

    Returns:
      The anchor (without its "#").
    """
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def _anchors(blocks: list[Block]) -> dict[int, str]:
    """{id(heading): its anchor}; a repeated anchor gets -1, -2, ... as on GitHub."""
    out, seen = {}, {}
    for b in blocks:
        if isinstance(b, Heading):
            a = anchor(b.text)
            n = seen.get(a, 0)
            seen[a] = n + 1
            out[id(b)] = a if n == 0 else f"{a}-{n}"
    return out


def _contents_markdown(blocks: list[Block], level: int) -> str:
    ids = _anchors(blocks)
    return "\n".join(
        f"- [{b.text}](#{ids[id(b)]})"
        for b in blocks
        if isinstance(b, Heading) and b.level == level
    )


def _contents_html(blocks: list[Block], level: int) -> str:
    ids = _anchors(blocks)
    items = "".join(
        f'<li><a href="#{ids[id(b)]}">{_inline(b.text)}</a></li>'
        for b in blocks
        if isinstance(b, Heading) and b.level == level
    )
    return f"<nav><ul>{items}</ul></nav>"


def _cell(v, digits: int) -> str:
    return v if isinstance(v, str) else format_value(v, digits)


_CODE = re.compile(r"(`[^`]+`)")  # the code spans of a text, as _inline reads them


def _md_plain(text: str, line_start: bool, one_line: bool) -> str:
    text = text.replace("\\", "\\\\")
    text = re.sub(r"<(?=[A-Za-z/!?])", r"\\<", text)  # an HTML tag, comment or autolink
    # a link or image, [text](url) or [text][ref]; a link to a heading of the report itself,
    # [text](#anchor), stays (the HTML page keeps those too, and only those)
    text = re.sub(r"\](?=\[|\((?!#))", r"\\]", text)
    text = re.sub(r"(\n {0,3})\[", r"\1\\[", text)  # a link definition: [ref]: url
    if line_start:
        text = re.sub(r"^( {0,3})\[", r"\1\\[", text)
    return text.replace("|", "\\|") if one_line else text


def _md(text: str, *, one_line: bool = False) -> str:
    """``text`` as Markdown that shows it as it is, as ``_inline`` does for HTML: its
    `code` spans and **bold** kept, and outside the code spans every backslash and each
    ``<``, ``]`` or ``[`` that would start HTML, a link or an image escaped, so that no text
    of a store (a sweep's description, a label, an error message) can add any to the
    report. ``one_line`` (a heading, a table cell): line breaks become spaces and ``|`` is
    escaped, in code spans too (GitHub's tables split a cell at any bare ``|``)."""
    if one_line:
        text = " ".join(text.splitlines())
    parts = _CODE.split(text)  # the odd parts are the code spans, literal in Markdown
    for i, part in enumerate(parts):
        if i % 2 == 0:
            parts[i] = _md_plain(part, line_start=i == 0 and not one_line, one_line=one_line)
        elif one_line:
            parts[i] = part.replace("|", "\\|")
    return "".join(parts)


def to_markdown(blocks: list[Block], root: Path) -> str:
    """The report as Markdown (GitHub's flavour).

    Args:
      blocks: the report's blocks.
      root: the report's folder: figures are linked relative to it.

    Returns:
      The Markdown text.
    """
    out = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + _md(b.text, one_line=True))
        elif isinstance(b, Para):
            out.append(_md(b.text))
        elif isinstance(b, Table):
            if not b.rows:
                out.append("(no rows)")
                continue
            keys = list(b.rows[0])
            head = [_md(k, one_line=True) for k in keys]
            lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(keys)]
            for i, r in enumerate(b.rows):
                cells = [_md(_cell(r[k], b.digits), one_line=True) for k in keys]
                cells = [f"**{c}**" if (i, k) in b.bold else c for c, k in zip(cells, keys)]
                lines.append("| " + " | ".join(cells) + " |")
            out.append("\n".join(lines))
        elif isinstance(b, Figure):
            rel = Path(b.path).resolve().relative_to(root.resolve())
            cap = _md(b.caption, one_line=True)
            out.append(f"![{cap}]({rel.as_posix()})\n\n*{cap}*")
        elif isinstance(b, Contents):
            out.append(_contents_markdown(blocks, b.level))
    return "\n\n".join(out) + "\n"


_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1200px; margin: 2em auto; padding: 0 1em;
       color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f3f3f3; }
td:first-child, th:first-child { text-align: left; }
figure { margin: 1.5em 0; }
figure img { max-width: 100%; }
figcaption { font-style: italic; color: #555; }
code { background: #f3f3f3; padding: 0 0.2em; }
"""

# Marks <body data-figures="loaded/total"> once the page has loaded: a test (and a
# reader's browser console) can tell that every embedded figure decoded.
_CHECK = """
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.setAttribute('data-figures', ok + '/' + imgs.length);
});
"""


def _inline(text: str) -> str:
    """Escape, then the little Markdown used in paragraphs: `code`, **bold** and links to
    the page's own headings, [text](#anchor)."""
    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\[([^\]]+)\]\((#[\w-]+)\)", r'<a href="\2">\1</a>', t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)


def to_html(blocks: list[Block], title: str) -> str:
    """The report as one self-contained HTML page (figures embedded, no network).

    Args:
      blocks: the report's blocks.
      title: the page's title.

    Returns:
      The HTML text.
    """
    body = []
    ids = _anchors(blocks)
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f'<h{b.level} id="{ids[id(b)]}">{_inline(b.text)}</h{b.level}>')
        elif isinstance(b, Contents):
            body.append(_contents_html(blocks, b.level))
        elif isinstance(b, Para):
            body.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, Table):
            if not b.rows:
                body.append("<p>(no rows)</p>")
                continue
            keys = list(b.rows[0])
            head = "".join(f"<th>{html.escape(k)}</th>" for k in keys)
            rows = []
            for i, r in enumerate(b.rows):
                cells = []
                for k in keys:
                    c = html.escape(_cell(r[k], b.digits))
                    cells.append(
                        f"<td><strong>{c}</strong></td>" if (i, k) in b.bold else f"<td>{c}</td>"
                    )
                rows.append("<tr>" + "".join(cells) + "</tr>")
            body.append(
                f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
            )
        elif isinstance(b, Figure):
            data = base64.b64encode(Path(b.path).read_bytes()).decode()
            cap = html.escape(b.caption)
            body.append(
                f'<figure><img src="data:image/png;base64,{data}" alt="{cap}">'
                f"<figcaption>{cap}</figcaption></figure>"
            )
    return (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n"
        f'<body data-figures="pending">\n' + "\n".join(body) + f"\n<script>{_CHECK}</script>\n"
        "</body></html>\n"
    )
