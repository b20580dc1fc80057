"""The report engine (layer 4): tables, Markdown, HTML and figures from one source.

(Being filled in: see the architecture issue. For now, the table-cell formatter shared by every
report.)
"""

from __future__ import annotations

import math

__all__ = ["fmt"]


def fmt(v, pct=False, digits=2, pct_digits=0):
    """Table cell: ``n/a`` for None/NaN, ``lo-hi`` for a range, a percentage or a number."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, (list, tuple)):
        return f"{v[0]:.0f}-{v[1]:.0f}"
    return f"{100 * v:.{pct_digits}f} %" if pct else f"{v:.{digits}f}"
