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

__all__ = ["ALL", "MAX_KEY_RESULTS", "REPORT_CARD", "Column", "FigureRef", "KeyResult", "Report", "ReportDefinition",
           "ReportSection", "Section", "report_card", "write_report", "Table", "default_cell", "fmt", "markdown_to_html", "new_figure",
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
    """A ``##`` section: ``blocks`` separated by blank lines (see :class:`Report`). A ``collapsed``
    section (long per-texture or per-world prose) is a closed ``<details>`` element in the HTML page."""

    title: str
    blocks: Sequence[Any] = field(default_factory=list)
    collapsed: bool = False


@dataclass(frozen=True)
class KeyResult:
    """One bullet of a report's "Key results": ``text`` with its numbers, and its ``verdict`` (a word or
    a short phrase: "holds", "fails", "within tolerance", ...)."""

    text: str
    verdict: str

    def __post_init__(self):
        if not self.verdict or "\n" in self.text or "\n" in self.verdict:
            raise ValueError(f"a key result is one line with a verdict: {self!r}")

    def to_markdown(self) -> str:
        return f"- {self.text}: **{self.verdict}**"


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
    "img{max-width:100%}code{background:#f4f4f4}"
    "details>summary{cursor:pointer}details>summary>h2{display:inline}</style>\n"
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


#: The most bullets a report's "Key results" may hold (a reader takes in six, not twenty).
MAX_KEY_RESULTS = 6


@dataclass
class Report:
    """A report: ``# title``, its "Key results" (bullets and one summary figure), the ``intro`` blocks,
    the ``sections`` and a ``## Figures`` section.

    Blocks (intro and each section's) are Markdown strings, lists of Markdown lines, Tables or
    FigureRefs, separated by one blank line (consecutive strings are lines of one block: put
    ``""`` between two paragraphs); ``sections`` are :class:`Section` s or
    ``(title, blocks)`` pairs; ``figures`` are FigureRefs, one line each under ``## Figures``;
    ``key_results`` are at most :data:`MAX_KEY_RESULTS` :class:`KeyResult` s.
    """

    title: str
    intro: Sequence[Any] = ()
    sections: Sequence[Any] = ()
    figures: Sequence[FigureRef] = ()
    key_results: Sequence[KeyResult] = ()
    summary_figure: FigureRef | None = None

    def __init__(self, title, *, intro=(), sections=(), figures=(), key_results=(), summary_figure=None):
        self.title = title
        self.intro = intro
        self.sections = [s if isinstance(s, Section) else Section(*s) for s in sections]
        self.figures = list(figures)
        self.key_results = list(key_results)
        if len(self.key_results) > MAX_KEY_RESULTS:
            raise ValueError(f"report {title!r}: {len(self.key_results)} key results, at most {MAX_KEY_RESULTS}")
        self.summary_figure = summary_figure

    def _head_chunks(self) -> list[list[str]]:
        chunks = [[f"# {self.title}"]]
        if self.key_results or self.summary_figure:
            chunks.append(["## Key results"])
            if self.key_results:
                chunks.append([k.to_markdown() for k in self.key_results])
            if self.summary_figure:
                chunks.append([self.summary_figure.to_markdown()])
        return chunks + _chunks(self.intro)

    def _tail_sections(self) -> list[Section]:
        return self.sections + ([Section("Figures", list(self.figures))] if self.figures else [])

    def markdown(self) -> str:
        """The whole report as Markdown (ends with a newline)."""
        chunks = self._head_chunks()
        for s in self._tail_sections():
            chunks += [[f"## {s.title}"]] + _chunks(s.blocks)
        return "\n\n".join("\n".join(c) for c in chunks) + "\n"

    def html(self, base_dir) -> str:
        """The HTML page: the same text as :meth:`markdown`, images read from ``base_dir`` and embedded;
        a collapsed section is a closed ``<details>`` element."""
        def md(chunks):
            return markdown_to_html("\n\n".join("\n".join(c) for c in chunks) + "\n", base_dir=base_dir)

        parts = [md(self._head_chunks())]
        for s in self._tail_sections():
            chunks = _chunks(s.blocks)
            body = md(chunks) if chunks else ""
            title = _markdown_parser().renderInline(s.title)
            if s.collapsed:
                parts.append(f"<details>\n<summary><h2>{title}</h2></summary>\n{body}</details>\n")
            else:
                parts.append(f"<h2>{title}</h2>\n{body}")
        return _PAGE.render(title=self.title, body="".join(parts))

    def write(self, out_dir, *, markdown_name="summary.md", html_name="index.html") -> Path:
        """Write the Markdown and the HTML page rendered from it into ``out_dir``; return the Markdown path.

        The HTML is built (and every image checked) before anything is written.
        """
        out = Path(out_dir)
        text = self.markdown()
        page = self.html(out) if html_name else None
        path = write_text_atomic(out / markdown_name, text)
        if html_name:
            write_text_atomic(out / html_name, page)
        return path


# -- the section registry of a report ------------------------------------------------------------
#: ``metrics=ALL``: the whole result of a section goes to ``metrics.json``.
ALL = "all"
_REQUIRED = object()


def _no_needs(ctx) -> list:
    return []


@dataclass(frozen=True, kw_only=True)
class ReportSection:
    """One section of a report, declared once: everything the report engine needs to plan, compute,
    format and record it.

    - ``key``: its entry in ``metrics.json`` and in the report's ``order``; ``title``: its heading.
    - ``compute(inputs, ctx, results) -> result``: pure, from the report's inputs (the analyses, the
      measured runs), its context and the results of the sections computed before it.
    - ``format(result, ctx) -> blocks``: the section's Markdown blocks (strings, Tables, FigureRefs);
      every number it quotes comes from ``result`` or ``ctx``.
    - ``metrics``: required. ``ALL`` (the whole result), a function ``result -> dict``, or ``None``
      for a section with no numbers of its own (a figure, a view of another section's result).
    - ``needs(ctx) -> [Need]``: the datasets it needs (reports that render), default none.
    - ``figures(result, ctx, out_dir)``: writes its figures into the report folder, default none.
    - ``key_results(result, ctx) -> [KeyResult]``: its bullets for the report's "Key results".
    - ``collapsed``: long per-item prose, a closed ``<details>`` in the HTML page.
    """

    key: str
    title: str
    compute: Callable[[Any, Any, dict], Any]
    format: Callable[[Any, Any], Any]
    metrics: Any = _REQUIRED
    needs: Callable[[Any], list] = _no_needs
    figures: Callable[[Any, Any, Path], Any] | None = None
    key_results: Callable[[Any, Any], Sequence[KeyResult]] | None = None
    collapsed: bool = False

    def metric_view(self, result):
        """The part of ``result`` that goes to ``metrics.json`` (``None``: nothing)."""
        if self.metrics is None:
            return None
        return result if self.metrics == ALL else self.metrics(result)


@dataclass(frozen=True)
class ReportDefinition:
    """A report as its sections: one registry entry per report (see :data:`REPORTS` in
    :mod:`vtcsuite.experiments.reports`).

    ``sections`` in the order they compute (a section may read the results of those before it);
    ``order``: the order they are shown, every key exactly once; ``summary_figure``: the path, in the
    report folder, of the one figure shown under "Key results" (a section's ``figures`` writes it).
    A section missing from ``order``, a key named twice or unknown, or a section that declares no
    ``metrics`` is an error when the definition is made (at import), not a silent omission.
    """

    name: str
    title: str
    sections: tuple
    order: tuple
    summary_figure: str | None = None
    summary_alt: str = "summary"
    #: the order of the sections' bullets under "Key results" (default: ``order``); keys it leaves out
    #: contribute none
    key_order: tuple | None = None

    def __post_init__(self):
        keys = [s.key for s in self.sections]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"report {self.name!r}: section key(s) {dup} declared twice")
        missing = [s.key for s in self.sections if s.metrics is _REQUIRED]
        if missing:
            raise ValueError(f"report {self.name!r}: section(s) {missing} declare no metrics (give metrics=ALL, "
                             "a function of the result, or None for a section with no numbers of its own)")
        order = list(self.order)
        not_shown = [k for k in keys if k not in order]
        unknown = [k for k in order if k not in keys]
        twice = sorted({k for k in order if order.count(k) > 1})
        if not_shown or unknown or twice:
            raise ValueError(f"report {self.name!r}: the order must name every section once; not shown: "
                             f"{not_shown}, unknown: {unknown}, twice: {twice}")
        bad = [k for k in (self.key_order or ()) if k not in keys]
        if bad:
            raise ValueError(f"report {self.name!r}: key_order names unknown section(s) {bad}")
        silent = [s.key for s in self.sections if s.key_results is not None and self.key_order is not None
                  and s.key not in self.key_order]
        if silent:
            raise ValueError(f"report {self.name!r}: section(s) {silent} have key results that key_order leaves out")

    def section(self, key: str) -> ReportSection:
        for s in self.sections:
            if s.key == key:
                return s
        raise KeyError(f"report {self.name!r} has no section {key!r} (it has {[s.key for s in self.sections]})")

    def compute(self, inputs, ctx, *, out_dir=None, log=None) -> dict:
        """Every section's result, in compute order; with ``out_dir``, each section's figures written there;
        ``log(key)`` is called before each section computes (progress of a long report)."""
        results: dict = {}
        for s in self.sections:
            if log is not None:
                log(s.key)
            results[s.key] = s.compute(inputs, ctx, results)
            if out_dir is not None and s.figures is not None:
                s.figures(results[s.key], ctx, Path(out_dir))
        return results

    def metrics(self, results: dict) -> dict:
        """The sections' metric views, by key (sections with ``metrics=None`` left out)."""
        out = {}
        for s in self.sections:
            v = s.metric_view(results[s.key])
            if v is not None:
                out[s.key] = v
        return out

    def key_results(self, results: dict, ctx) -> list:
        """The sections' key results in ``key_order`` (at most :data:`MAX_KEY_RESULTS` in all)."""
        out = []
        for k in self.key_order or self.order:
            s = self.section(k)
            if s.key_results is not None:
                out.extend(s.key_results(results[k], ctx))
        if len(out) > MAX_KEY_RESULTS:
            raise ValueError(f"report {self.name!r}: {len(out)} key results, at most {MAX_KEY_RESULTS}")
        return out

    def shown_sections(self, results: dict, ctx) -> dict:
        """``key -> Section`` in display order; a section whose format gives no block (one that only draws
        the summary figure) is not shown."""
        out = {}
        for k in self.order:
            s = self.section(k)
            blocks = s.format(results[k], ctx)
            if _chunks(blocks):
                out[k] = Section(s.title, blocks, s.collapsed)
        return out

    def report(self, results: dict, ctx, *, intro=(), extra_sections=(), figures=()) -> Report:
        """The :class:`Report`: key results and the summary figure first, then ``intro``, the sections in
        order and ``extra_sections``."""
        fig = FigureRef(self.summary_figure, self.summary_alt) if self.summary_figure else None
        return Report(self.title, key_results=self.key_results(results, ctx), summary_figure=fig, intro=intro,
                      sections=[*self.shown_sections(results, ctx).values(), *extra_sections], figures=figures)


#: The file each report folder carries for the landing page: its title, headline, key results, figure.
REPORT_CARD = "report.json"


def report_card(definition: ReportDefinition, report: Report, *, command: str | None = None) -> dict:
    """The landing page's view of a written report (:data:`REPORT_CARD`)."""
    keys = [{"verdict": k.verdict, "text": k.text} for k in report.key_results]
    return {"format": "vtcsuite-report-card/1", "name": definition.name, "title": report.title,
            "headline": keys[0] if keys else None, "key_results": keys,
            "summary_figure": definition.summary_figure, "command": command}


def write_report(definition: ReportDefinition, report: Report, out_dir, *, markdown_name="summary.md",
                 command: str | None = None) -> Path:
    """Write ``report`` (Markdown and HTML) and its :data:`REPORT_CARD` into ``out_dir``; returns the Markdown path."""
    out = Path(out_dir)
    path = report.write(out, markdown_name=markdown_name)
    write_json_atomic(out / REPORT_CARD, report_card(definition, report, command=command))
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
