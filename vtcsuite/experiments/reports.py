"""Every report of the suite, one registry entry each, and the landing page that lists them.

:data:`REPORTS` names each report's :class:`~vtcsuite.reporting.ReportDefinition` (by reference,
so this table imports none of the experiments), the folder it is committed in under ``reports/`` and
the command that regenerates it. A new report is one module exporting a ``DEFINITION`` and one entry
here; ``tests/test_report_registry.py`` resolves every entry.

The landing page (``reports/index.html``) shows each report's title, its headline (the first key
result), its summary figure as a thumbnail and a link. It is built from the ``report.json`` card each
report writes beside its page (:func:`vtcsuite.reporting.write_report`), so it never recomputes a
number. The report commands refresh it after they write (:func:`refresh_landing_page`) only where a
landing page the suite wrote already stands in the report folder's parent; ``vtcsuite reports-index
DIR`` creates one.
"""

from __future__ import annotations

import io
import json
import os
import sys
from dataclasses import dataclass
from html import escape
from pathlib import Path

from vtcsuite.errors import UsageError, VtcsuiteError
from vtcsuite.fileio import write_text_atomic
from vtcsuite.outputs import INVENTORY, output_folder, read_inventory
from vtcsuite.registry import load_reference
from vtcsuite.reporting import REPORT_CARD

__all__ = ["GENERATOR", "LANDING_PAGE", "REPORTS", "ReportEntry", "definition", "has_landing_page", "landing_page_html", "read_cards",
           "refresh_landing_page", "write_landing_page"]

#: The landing page's file name in the folder that holds the report folders.
LANDING_PAGE = "index.html"
#: The mark in the landing page's head that tells it from a report's own ``index.html``.
GENERATOR = '<meta name="generator" content="vtcsuite reports-index">'



@dataclass(frozen=True)
class ReportEntry:
    """One report: its definition (``module:attribute``), its folder under ``reports/`` and its command."""

    name: str
    definition: str
    folder: str
    command: str


#: Every report, in the order of the landing page.
REPORTS: tuple = (
    ReportEntry("paper", "vtcsuite.experiments.paper:DEFINITION", "paper", "vtcsuite reproduce --quick"),
    ReportEntry("ttc", "vtcsuite.experiments.ttc_report:DEFINITION", "ttc", "vtcsuite ttc-report --out reports/ttc"),
    ReportEntry("theory", "vtcsuite.experiments.theory_report:DEFINITION", "theory",
                "vtcsuite theory --out reports/theory"),
    ReportEntry("renderer", "vtcsuite.experiments.renderer_validation:DEFINITION", "renderer",
                "vtcsuite validate-renderer --out reports/renderer"),
    ReportEntry("datasets", "vtcsuite.experiments.dfd_report:DEFINITION", "datasets",
                "vtcsuite dfd-report --out reports/datasets"),
    ReportEntry("navigation", "vtcsuite.experiments.navigation_report:DEFINITION", "navigation",
                "vtcsuite navigation-report --out reports/navigation"),
    ReportEntry("stereo", "vtcsuite.experiments.stereo_report:DEFINITION", "stereo",
                "vtcsuite stereo-report --out reports/stereo"),
)
_ORDER = {e.folder: k for k, e in enumerate(REPORTS)}


def definition(name: str):
    """The :class:`~vtcsuite.reporting.ReportDefinition` of report ``name`` (imported on demand)."""
    for e in REPORTS:
        if e.name == name:
            return load_reference(e.definition, what=f"report {name!r}")[0]
    raise KeyError(f"no report {name!r}; the reports are {[e.name for e in REPORTS]}")


def read_cards(root) -> list:
    """``(folder, card)`` for every report folder directly under ``root`` that has a readable card, in
    :data:`REPORTS` order (others after, by name)."""
    root = Path(root)
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink()):
        try:
            card = json.loads((d / REPORT_CARD).read_text())
        except (OSError, ValueError):
            continue
        if isinstance(card, dict) and card.get("format", "").startswith("vtcsuite-report-card/"):
            out.append((d.name, card))
    return sorted(out, key=lambda fc: (_ORDER.get(fc[0], len(_ORDER)), fc[0]))


_STYLE = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:0 1em}"
          ".cards{display:grid;grid-template-columns:repeat(auto-fill,minmax(340px,1fr));gap:16px}"
          ".card{border:1px solid #ccc;border-radius:6px;padding:10px}.card h2{font-size:17px;margin:0 0 6px}"
          ".card img{width:100%;border:1px solid #eee}.card p{font-size:14px;margin:6px 0}"
          ".verdict{font-weight:bold}.cmd{font-size:12px;color:#555}code{background:#f4f4f4}")


def landing_page_html(root) -> str:
    """The landing page of the report folders under ``root`` (links and thumbnails relative to it)."""
    cards = []
    for folder, card in read_cards(root):
        head = card.get("headline") or {}
        fig = card.get("summary_figure")
        img = (f'<a href="{escape(folder)}/index.html"><img src="{escape(folder)}/{escape(fig)}" '
               f'alt="{escape(card["title"])}: summary figure"></a>' if fig and (Path(root) / folder / fig).is_file()
               else "")
        headline = (f'<p><span class="verdict">{escape(head["verdict"])}</span>: {escape(head["text"])}</p>'
                    if head else "<p>(no key results)</p>")
        cmd = f'<p class="cmd">regenerate: <code>{escape(card["command"])}</code></p>' if card.get("command") else ""
        cards.append(f'<div class="card"><h2><a href="{escape(folder)}/index.html">{escape(card["title"])}</a></h2>'
                     f"{headline}{img}{cmd}</div>")
    return ("<!doctype html>\n<html><head><meta charset=\"utf-8\">" + GENERATOR + "<title>vtcsuite reports</title>\n"
            f"<style>{_STYLE}</style></head><body>\n<h1>vtcsuite reports</h1>\n"
            "<p>Each report opens with its key results; the line here is the first of them.</p>\n"
            f'<div class="cards">\n' + "\n".join(cards) + "\n</div>\n</body></html>\n")


def write_landing_page(root, *, overwrite: bool = False, stream=None) -> Path:
    """Write the landing page of ``root``'s report folders (an output folder of its own: the report
    folders inside keep their inventories; any other file there is the user's and is kept). A report
    folder (one with its own ``report.json``) is refused: its ``index.html`` is the report's page."""
    root = Path(root)
    if (root / REPORT_CARD).is_file():
        raise UsageError(f"reports-index {str(root)!r}: this is a report folder (it has {REPORT_CARD}); give the "
                         "folder that holds the report folders")
    with output_folder(root, overwrite=overwrite, option="reports-index", stream=stream):
        return write_text_atomic(root / LANDING_PAGE, landing_page_html(root))


def has_landing_page(root) -> bool:
    """Whether ``root`` holds a landing page the suite wrote: listed in its inventory, marked
    :data:`GENERATOR`, and ``root`` is not itself a report folder (whose ``index.html`` is its page)."""
    root = Path(root)
    if not (root / INVENTORY).is_file() or (root / REPORT_CARD).exists() or LANDING_PAGE not in read_inventory(root):
        return False
    try:
        with open(root / LANDING_PAGE, encoding="utf-8", errors="replace") as f:
            return GENERATOR in f.read(4096)
    except OSError:
        return False


def refresh_landing_page(report_dir, *, stream=None) -> Path | None:
    """After a report is written into ``report_dir``: rewrite the landing page of its parent when one
    written by the suite stands there (never creates one in a folder of the user's); returns its path.
    Best effort: the report is written whatever happens here, so a page that cannot be refreshed (edited
    by the user, its folder locked by another command) is one note on ``stream`` (default stderr)."""
    root = Path(os.path.abspath(report_dir)).parent
    if not has_landing_page(root):
        return None
    try:
        return write_landing_page(root, overwrite=True, stream=io.StringIO())
    except VtcsuiteError as exc:
        print(f"note: the landing page {root / LANDING_PAGE} was not refreshed: {exc}", file=stream or sys.stderr)
        return None
