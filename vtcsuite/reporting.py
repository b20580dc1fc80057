"""The report engine (layer 4): tables, Markdown, HTML and figures from one source.

- :class:`Table` of :class:`Column` s over row dicts: the same data as a GitHub pipe table
  (:meth:`Table.to_markdown`), a CSV of raw values (:meth:`Table.to_csv`) and HTML
  (:meth:`Table.to_html`).
- :class:`Report` of :class:`Section` s: one Markdown text (:meth:`Report.markdown`), and
  :meth:`Report.write` renders ``index.html`` from that same text with markdown-it-py and a jinja2
  template, every image embedded as a data URI, so the page is self-contained and shows exactly
  what ``summary.md`` says.
- Figures are :class:`matplotlib.figure.Figure` objects (:func:`new_figure`), never pyplot, so the
  library leaves matplotlib's global backend alone; :func:`save_figure` writes PNGs atomically,
  without the matplotlib version in their metadata.
- :func:`write_metrics`: ``metrics.json`` as strict JSON, written once, atomically.

matplotlib is imported inside the figure functions on purpose: it is heavy, and a report without
figures (or the command line's start-up) does not need it.
"""

from __future__ import annotations

import base64
import csv
import io
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2
from markdown_it import MarkdownIt

from vtcsuite.fileio import write_bytes_atomic, write_json_atomic, write_text_atomic

__all__ = ["Column", "FigureRef", "Report", "Section", "Table", "default_cell", "fmt", "markdown_to_html", "new_figure",
           "save_figure", "write_metrics"]


def fmt(v, pct=False, digits=2, pct_digits=0):
    """Table cell: ``n/a`` for None/NaN, ``lo-hi`` for a range, a percentage or a number."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, (list, tuple)):
        return f"{v[0]:.0f}-{v[1]:.0f}"
    return f"{100 * v:.{pct_digits}f} %" if pct else f"{v:.{digits}f}"


# -- tables -----------------------------------------------------------------------------------

_ALIGN_RULE = {"right": "---:", "left": "---", "center": ":--:"}


@dataclass(frozen=True)
class Column:
    """One table column.

    ``key``: the row dict key of its value (default: ``header``), or a callable ``row -> value``
    for a cell computed from several fields. ``fmt``: value -> Markdown cell text (default
    :func:`default_cell`: strings as they are, integers by ``str``, numbers by :func:`fmt`). ``align``: ``"right"`` (``---:``), ``"left"`` (``---``) or ``"center"`` (``:--:``).
    """

    header: str
    key: str | Callable[[dict], Any] | None = None
    fmt: Callable[[Any], str] | None = None
    align: str = "right"

    def __post_init__(self):
        if self.align not in _ALIGN_RULE:
            raise ValueError(f"Column {self.header!r}: align must be one of {sorted(_ALIGN_RULE)}, got {self.align!r}")

    def value(self, row: dict):
        k = self.header if self.key is None else self.key
        return k(row) if callable(k) else row[k]

    def cell(self, row: dict) -> str:
        return (self.fmt or default_cell)(self.value(row))


def default_cell(v) -> str:
    """The default cell text: strings as they are, integers with ``str``, anything else by :func:`fmt`."""
    if isinstance(v, str):
        return v
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    return fmt(v)


def _cell_md(text: str) -> str:
    return str(text).replace("|", r"\|")


@dataclass
class Table:
    """Rows (dicts, or sequences matched to ``columns`` by position) under ``columns``.

    ``caption``: an optional Markdown paragraph written just above the table.
    """

    columns: Sequence[Column]
    rows: Sequence[Any]
    caption: str | None = None

    def __init__(self, columns, rows, *, caption=None):
        self.columns = [c if isinstance(c, Column) else Column(str(c)) for c in columns]
        self.rows = [self._as_dict(r) for r in rows]
        self.caption = caption

    def _as_dict(self, row) -> dict:
        if isinstance(row, dict):
            return row
        row = list(row)
        if len(row) != len(self.columns):
            raise ValueError(f"table row {row!r} has {len(row)} cells, the table {len(self.columns)} columns")
        return {self._key(c): v for c, v in zip(self.columns, row)}

    @staticmethod
    def _key(c: Column):
        if callable(c.key):
            raise TypeError(f"column {c.header!r} computes its value from a row dict: give rows as dicts")
        return c.header if c.key is None else c.key

    def to_markdown(self) -> list[str]:
        """The GitHub pipe table, one string per line (caption and a blank line first, if any)."""
        lines = [self.caption, ""] if self.caption else []
        lines.append("| " + " | ".join(_cell_md(c.header) for c in self.columns) + " |")
        lines.append("|" + "".join(_ALIGN_RULE[c.align] + "|" for c in self.columns))
        for r in self.rows:
            lines.append("| " + " | ".join(_cell_md(c.cell(r)) for c in self.columns) + " |")
        return lines

    def to_html(self) -> str:
        """The table (and caption) as HTML, rendered from :meth:`to_markdown` by markdown-it-py."""
        return markdown_to_html("\n".join(self.to_markdown()) + "\n")

    def to_csv(self, path, *, keys: Sequence[str] | None = None, float_format: str = ".6g") -> Path:
        """Write raw values as CSV (atomically): header = the keys, floats as ``format(v, float_format)``.

        ``keys``: the row keys to write, in order (default: the columns' keys). ``None`` values are
        written as empty cells, other values with ``str``.
        """
        keys = [self._key(c) for c in self.columns] if keys is None else list(keys)
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(keys)
        for r in self.rows:
            w.writerow([_csv_value(r[k], float_format) for k in keys])
        return write_text_atomic(path, buf.getvalue())

    @classmethod
    def from_records(cls, rows: Sequence[dict], *, caption=None) -> Table:
        """A table with one column per key of the first row (in its order), for raw CSV output."""
        rows = list(rows)
        if not rows:
            raise ValueError("Table.from_records: no rows")
        return cls([Column(k) for k in rows[0]], rows, caption=caption)


def _csv_value(v, float_format):
    if v is None:
        return ""
    if isinstance(v, bool):
        return v
    if isinstance(v, float) or type(v).__name__.startswith("float"):  # numpy floats too
        return format(float(v), float_format)
    return v


# -- documents --------------------------------------------------------------------------------


@dataclass(frozen=True)
class FigureRef:
    """An image of the report: ``path`` relative to the report folder, ``alt`` its text."""

    path: str
    alt: str

    def to_markdown(self) -> str:
        return f"![{self.alt}]({Path(self.path).as_posix()})"


@dataclass
class Section:
    """A ``##`` section: ``blocks`` separated by blank lines (see :class:`Report`)."""

    title: str
    blocks: Sequence[Any] = field(default_factory=list)


def _chunks(blocks) -> list[list[str]]:
    """Blocks -> chunks of Markdown lines; chunks are separated by one blank line.

    A block is a Markdown string (possibly several lines), a list of blocks, a :class:`Table` or a
    :class:`FigureRef`. Consecutive strings are *lines* of one chunk (so today's lists of Markdown
    lines, with ``""`` between paragraphs and hand-made tables, keep their exact text); a Table, a
    nested list or a run of FigureRefs (one image per line) starts a chunk of its own.
    """
    if isinstance(blocks, (str, Table, FigureRef)):
        blocks = [blocks]
    out: list[list[str]] = []
    lines = figs = None
    for b in blocks:
        if isinstance(b, str):
            if lines is None:
                lines, figs = [], None
                out.append(lines)
            lines.extend(b.split("\n"))
        elif isinstance(b, FigureRef):
            if figs is None:
                figs, lines = [], None
                out.append(figs)
            figs.append(b.to_markdown())
        elif isinstance(b, Table):
            lines = figs = None
            out.append(b.to_markdown())
        elif isinstance(b, (list, tuple)):
            lines = figs = None
            out.extend(_chunks(b))
        else:
            raise TypeError(f"report block of type {type(b).__name__}: need str, list, Table or FigureRef")
    return [c for c in out if any(line.strip() for line in c)]


_PAGE = jinja2.Environment(autoescape=True).from_string(
    "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>{{ title }}</title>\n"
    "<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 1em}"
    "table{border-collapse:collapse;font-size:13px;margin:0.5em 0}"
    "td,th{border:1px solid #ccc;padding:3px 6px;text-align:right}td:first-child,th:first-child{text-align:left}"
    "img{max-width:100%}code{background:#f4f4f4}</style>\n"
    "</head><body>\n{{ body | safe }}</body></html>\n")


def _markdown_parser() -> MarkdownIt:
    # CommonMark with GitHub tables; raw HTML in the Markdown is escaped, not passed through.
    return MarkdownIt("commonmark", {"html": False}).enable("table")


def _images(tokens):
    for t in tokens:
        if t.type == "image":
            yield t
        if t.children:
            yield from _images(t.children)


_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".gif": "image/gif",
         ".svg": "image/svg+xml", ".webp": "image/webp"}


def markdown_to_html(text: str, *, base_dir=None) -> str:
    """HTML of Markdown ``text`` (markdown-it-py, tables on).

    With ``base_dir``, every image is embedded as a data URI read from ``base_dir / src``; an image
    whose file does not exist, or that is not a local file, raises ``ValueError`` naming it.
    """
    md = _markdown_parser()
    env: dict = {}
    tokens = md.parse(text, env)
    if base_dir is not None:
        base = Path(base_dir)
        for t in _images(tokens):
            src = t.attrGet("src") or ""
            if _SCHEME.match(src):
                raise ValueError(f"image {src!r}: not a local file, cannot be embedded")
            path = base / src
            if not path.is_file():
                raise ValueError(f"image {src!r}: {path} does not exist")
            mime = _MIME.get(path.suffix.lower(), "application/octet-stream")
            t.attrSet("src", f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii"))
    return md.renderer.render(tokens, md.options, env)


@dataclass
class Report:
    """A report: ``# title``, the ``intro`` blocks, the ``sections`` and a ``## Figures`` section.

    Blocks (intro and each section's) are Markdown strings, lists of Markdown lines, Tables or
    FigureRefs, separated by one blank line (consecutive strings are lines of one block: put
    ``""`` between two paragraphs); ``sections`` are :class:`Section` s or
    ``(title, blocks)`` pairs; ``figures`` are FigureRefs, one line each under ``## Figures``.
    """

    title: str
    intro: Sequence[Any] = ()
    sections: Sequence[Any] = ()
    figures: Sequence[FigureRef] = ()

    def __init__(self, title, *, intro=(), sections=(), figures=()):
        self.title = title
        self.intro = intro
        self.sections = [s if isinstance(s, Section) else Section(*s) for s in sections]
        self.figures = list(figures)

    def markdown(self) -> str:
        """The whole report as Markdown (ends with a newline)."""
        chunks = [[f"# {self.title}"]] + _chunks(self.intro)
        for s in self.sections:
            chunks += [[f"## {s.title}"]] + _chunks(s.blocks)
        if self.figures:
            chunks += [["## Figures"], [f.to_markdown() for f in self.figures]]
        return "\n\n".join("\n".join(c) for c in chunks) + "\n"

    def html(self, base_dir) -> str:
        """The HTML page of :meth:`markdown`, images read from ``base_dir`` and embedded."""
        return _PAGE.render(title=self.title, body=markdown_to_html(self.markdown(), base_dir=base_dir))

    def write(self, out_dir, *, markdown_name="summary.md", html_name="index.html") -> Path:
        """Write the Markdown and the HTML page rendered from it into ``out_dir``; return the Markdown path.

        The HTML is built (and every image checked) before anything is written.
        """
        out = Path(out_dir)
        text = self.markdown()
        page = _PAGE.render(title=self.title, body=markdown_to_html(text, base_dir=out))
        path = write_text_atomic(out / markdown_name, text)
        if html_name:
            write_text_atomic(out / html_name, page)
        return path


# -- figures and metrics ----------------------------------------------------------------------


def new_figure(**kw):
    """A :class:`matplotlib.figure.Figure` (``kw`` as for it, e.g. ``figsize``), made without pyplot.

    Nothing global changes: no backend switch, no pyplot figure manager (nothing to close).
    """
    from matplotlib.figure import Figure  # deferred: matplotlib is heavy and only figures need it

    return Figure(**kw)


def save_figure(fig, path, *, dpi) -> Path:
    """Write ``fig`` as a PNG at ``dpi``, atomically; no ``Software`` tag, so the bytes do not carry
    the matplotlib version."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": None})
    return write_bytes_atomic(path, buf.getvalue())


def write_metrics(path, metrics) -> Path:
    """Write ``metrics`` as strict JSON (sorted keys, NaN/inf as null), once, atomically."""
    return write_json_atomic(path, metrics)
