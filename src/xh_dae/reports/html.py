"""A small builder for self-contained HTML reports (no external CSS, JS or image files).

A report is a list of blocks — headings, paragraphs, lists, tables and figures — rendered to
one HTML5 page with an inline style sheet. Figures are Matplotlib ``Figure`` objects rendered
to PNG once and embedded as ``data:image/png;base64,...`` URIs, so the page opens offline and
can be mailed as a single file. All text is HTML-escaped unless passed through
:meth:`HtmlReport.raw`. The page is written atomically with :func:`xh_dae.io.write_text`.

Examples
--------
>>> from xh_dae.reports.html import HtmlReport
>>> rep = HtmlReport("Demo")
>>> rep.heading("Numbers", id="numbers")
>>> rep.table([[1, 2.5], [3, 4.25]], header=["n", "x [m]"], formats={"x [m]": "{:.2f}"})
>>> '<td class="num">2.50</td>' in rep.render()
True
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io as _io
import logging
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..io import write_text

log = logging.getLogger(__name__)

#: the inline style sheet of every report (kept small and print-friendly)
DEFAULT_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Helvetica, Arial, sans-serif;
       max-width: 980px; margin: 2em auto; padding: 0 1em; line-height: 1.45; color: #222; }
h1 { font-size: 1.7em; border-bottom: 2px solid #345; padding-bottom: .2em; }
h2 { font-size: 1.35em; margin-top: 1.8em; border-bottom: 1px solid #ccd; }
h3 { font-size: 1.1em; margin-top: 1.4em; }
table { border-collapse: collapse; margin: .8em 0 1.2em; font-size: .92em; }
caption { caption-side: top; text-align: left; font-weight: 600; padding-bottom: .3em; }
th, td { border: 1px solid #ccd; padding: .25em .6em; vertical-align: top; }
th { background: #eef1f6; text-align: left; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
figure { margin: 1.2em 0 2em; }
figure img { max-width: 100%; height: auto; border: 1px solid #e4e6eb; }
figcaption { font-size: .92em; color: #333; margin-top: .4em; }
.note { background: #f7f7f2; border-left: 4px solid #b9a55a; padding: .5em 1em; }
.meta { color: #666; font-size: .85em; }
nav.toc ul { columns: 2; }
code { background: #f2f2f2; padding: 0 .2em; }
"""


def _slug(text: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s or "section"


def figure_to_png(fig, dpi: float = 110, **savefig_kw) -> bytes:
    """Render a Matplotlib ``Figure`` to PNG bytes (``bbox_inches="tight"`` by default).

    Parameters
    ----------
    fig
        A ``matplotlib.figure.Figure`` (pyplot is not needed).
    dpi
        Resolution; 100–120 keeps an embedded report small.
    **savefig_kw
        Passed on to ``Figure.savefig``.
    """
    savefig_kw.setdefault("bbox_inches", "tight")
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **savefig_kw)
    return buf.getvalue()


def png_data_uri(png: bytes) -> str:
    """``data:image/png;base64,...`` URI of PNG bytes."""
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def format_cell(value, fmt: str | Callable | None = None) -> str:
    """Text of one table cell.

    Parameters
    ----------
    value
        Any value; ``None`` and non-finite floats show as an en dash.
    fmt
        A ``str.format`` pattern (``"{:.3f}"``), a callable ``value -> str``, or ``None``
        (floats then use ``"{:.6g}"``, everything else ``str``).
    """
    if value is None:
        return "–"
    if isinstance(value, float) and not math.isfinite(value):
        return "–"
    if callable(fmt):
        return str(fmt(value))
    if fmt is not None:
        return fmt.format(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _is_number(v) -> bool:
    """True for int/float cells (after :func:`_py`), which are right-aligned."""
    return isinstance(v, int | float) and not isinstance(v, bool)


@dataclass
class FigureBlock:
    """A figure as stored in a report: its PNG bytes, caption, anchor id and alt text."""

    png: bytes
    caption: str
    id: str
    alt: str
    number: int


class HtmlReport:
    """Build a self-contained HTML page block by block, then :meth:`render` or :meth:`write`.

    Parameters
    ----------
    title
        Page title (also the ``<h1>``).
    subtitle
        Optional line under the title (escaped).
    css
        Style sheet inlined in ``<head>`` (default :data:`DEFAULT_CSS`).
    dpi
        Default resolution of embedded figures.

    Notes
    -----
    Every ``add``-style method returns ``None`` except :meth:`figure`, which returns the
    :class:`FigureBlock` (so a caller can also save the same PNG bytes to a file without
    rendering the figure twice). Figures are numbered 1, 2, ... in order of addition unless a
    label is given.
    """

    def __init__(self, title: str, subtitle: str | None = None, css: str = DEFAULT_CSS, dpi: float = 110):
        self.title = title
        self.subtitle = subtitle
        self.css = css
        self.dpi = dpi
        self._blocks: list[str] = []
        self._ids: set[str] = set()
        self._toc: list[tuple[int, str, str]] = []
        self.figures: list[FigureBlock] = []

    # ------------------------------------------------------------------ helpers
    def _unique_id(self, wanted: str) -> str:
        base = _slug(wanted)
        cand, i = base, 1
        while cand in self._ids:
            i += 1
            cand = f"{base}-{i}"
        self._ids.add(cand)
        return cand

    # ------------------------------------------------------------------ blocks
    def heading(self, text: str, level: int = 2, id: str | None = None) -> None:
        """Add ``<h2>`` (default) … ``<h6>`` with an anchor id (listed in the table of contents)."""
        if not 2 <= level <= 6:
            raise ValueError("heading level must be 2..6 (the title is the only <h1>)")
        hid = self._unique_id(id or text)
        self._toc.append((level, hid, text))
        self._blocks.append(f'<h{level} id="{hid}">{html.escape(text)}</h{level}>')

    def paragraph(self, text: str, cls: str | None = None) -> None:
        """Add a paragraph of plain text (escaped); ``cls`` sets its CSS class (e.g. ``"note"``)."""
        c = f' class="{html.escape(cls)}"' if cls else ""
        self._blocks.append(f"<p{c}>{html.escape(text)}</p>")

    def bullets(self, items: Iterable[str], ordered: bool = False, cls: str | None = None) -> None:
        """Add a bulleted (or numbered) list of plain-text items."""
        tag = "ol" if ordered else "ul"
        c = f' class="{html.escape(cls)}"' if cls else ""
        lis = "".join(f"<li>{html.escape(str(t))}</li>" for t in items)
        self._blocks.append(f"<{tag}{c}>{lis}</{tag}>")

    def raw(self, markup: str) -> None:
        """Add trusted HTML markup verbatim (not escaped; keep it self-contained)."""
        self._blocks.append(markup)

    def table(self, rows, header: Sequence[str] | None = None, caption: str | None = None,
              id: str | None = None, formats: Mapping[str, str | Callable] | None = None,
              index: bool = False) -> None:
        """Add a table.

        Parameters
        ----------
        rows
            A pandas ``DataFrame`` (its columns are the header), a list of mappings (keys of the
            first row are the header), or a list of sequences (give ``header``).
        header
            Column names (required for a list of sequences; selects/orders columns otherwise).
        caption
            Table caption (escaped).
        id
            Anchor id of the ``<table>`` (made unique).
        formats
            Column name -> format (see :func:`format_cell`); numbers are right-aligned.
        index
            For a DataFrame: include its index as the first column.
        """
        formats = dict(formats or {})
        header, body = self._normalise_rows(rows, header, index)
        tid = f' id="{self._unique_id(id)}"' if id else ""
        parts = [f"<table{tid}>"]
        if caption:
            parts.append(f"<caption>{html.escape(caption)}</caption>")
        parts.append("<thead><tr>" + "".join(f'<th scope="col">{html.escape(str(h))}</th>' for h in header)
                     + "</tr></thead><tbody>")
        for r in body:
            cells = []
            for h, v in zip(header, r):
                cls = ' class="num"' if _is_number(v) else ""
                cells.append(f"<td{cls}>{html.escape(format_cell(v, formats.get(h)))}</td>")
            parts.append("<tr>" + "".join(cells) + "</tr>")
        parts.append("</tbody></table>")
        self._blocks.append("".join(parts))

    @staticmethod
    def _normalise_rows(rows, header, index):
        if hasattr(rows, "to_dict") and hasattr(rows, "columns"):  # pandas DataFrame
            df = rows.reset_index() if index else rows
            cols = list(header) if header is not None else [str(c) for c in df.columns]
            sel = df[list(header)] if header is not None else df
            body = [[_py(v) for v in rec] for rec in sel.itertuples(index=False, name=None)]
            return cols, body
        rows = list(rows)
        if rows and isinstance(rows[0], Mapping):
            cols = list(header) if header is not None else list(rows[0].keys())
            return cols, [[_py(r.get(c)) for c in cols] for r in rows]
        if header is None:
            raise ValueError("table(): give header= for rows that are plain sequences")
        cols = list(header)
        body = [[_py(v) for v in r] for r in rows]
        for r in body:
            if len(r) != len(cols):
                raise ValueError(f"table(): a row has {len(r)} cells, the header {len(cols)}")
        return cols, body

    def figure(self, fig, caption: str, id: str | None = None, alt: str | None = None,
               label: str | None = None, dpi: float | None = None, close: bool = True) -> FigureBlock:
        """Add a Matplotlib figure, embedded as a base64 PNG, with a numbered caption.

        Parameters
        ----------
        fig
            A ``matplotlib.figure.Figure``, or PNG bytes already rendered.
        caption
            Caption text (escaped); shown after ``"Figure N. "`` (or ``label``).
        id
            Anchor id of the ``<figure>``.
        alt
            Alternative text of the image (default: the caption's first sentence).
        label
            Replaces the automatic ``"Figure N"`` prefix (e.g. ``"Fig 2(a)"``).
        dpi
            Resolution (default: the report's).
        close
            Release the figure's canvas memory after rendering.

        Returns
        -------
        FigureBlock
            With the PNG bytes, so the same image can also be written to a file.
        """
        png = fig if isinstance(fig, bytes | bytearray) else figure_to_png(fig, dpi or self.dpi)
        if close and not isinstance(fig, bytes | bytearray):
            fig.clear()
        number = len(self.figures) + 1
        fid = self._unique_id(id or f"figure-{number}")
        prefix = label if label is not None else f"Figure {number}"
        alt = alt if alt is not None else caption.split(". ")[0]
        blk = FigureBlock(bytes(png), caption, fid, alt, number)
        self.figures.append(blk)
        self._blocks.append(
            f'<figure id="{fid}"><img src="{png_data_uri(blk.png)}" alt="{html.escape(alt, quote=True)}">'
            f"<figcaption><strong>{html.escape(prefix)}.</strong> {html.escape(caption)}</figcaption></figure>")
        return blk

    # ------------------------------------------------------------------ output
    def render(self, toc: bool = True, footer: str | None = None) -> str:
        """The complete HTML5 page as a string.

        Parameters
        ----------
        toc
            Insert a table of contents of the ``<h2>`` headings after the title.
        footer
            Plain text for a small line at the end (default: generation time).
        """
        head = (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
                f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
                f"<title>{html.escape(self.title)}</title>\n<style>{self.css}</style>\n</head>\n<body>\n")
        parts = [head, f"<h1>{html.escape(self.title)}</h1>"]
        if self.subtitle:
            parts.append(f'<p class="meta">{html.escape(self.subtitle)}</p>')
        entries = [(hid, text) for level, hid, text in self._toc if level == 2]
        if toc and entries:
            parts.append('<nav class="toc"><strong>Contents</strong><ul>'
                         + "".join(f'<li><a href="#{hid}">{html.escape(t)}</a></li>' for hid, t in entries)
                         + "</ul></nav>")
        parts.extend(self._blocks)
        if footer is None:
            footer = "Generated " + _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
        if footer:
            parts.append(f'<p class="meta">{html.escape(footer)}</p>')
        parts.append("</body>\n</html>\n")
        return "\n".join(parts)

    def write(self, path, toc: bool = True, footer: str | None = None,
              protect: tuple[Path, ...] = ()) -> Path:
        """Render and write the page atomically to ``path`` (see :func:`xh_dae.io.write_text`)."""
        out = write_text(path, self.render(toc=toc, footer=footer), protect)
        log.debug("wrote %s (%d figures)", out, len(self.figures))
        return out


def _py(v):
    """NumPy scalars -> Python scalars (so that formatting and type tests behave)."""
    if hasattr(v, "item") and type(v).__module__ == "numpy":
        return v.item()
    return v
