"""Analysis windows (fixations): named pixel boxes of the frame in which the IQM is measured.

Layer 1 (scene content), because a spec names its windows (``iqm.grid``, ``iqm.windows_px``) and
is checked against them when it loads; :mod:`vtcsuite.analysis.windows` measures in them.
:func:`grid_windows` tiles the frame inside a margin of the offsets, :func:`box_windows` takes a
user's boxes; :func:`check_window` says why a window must keep its offsets inside the frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Window", "box_windows", "check_frame", "check_offsets", "check_window", "grid_windows"]


@dataclass(frozen=True)
class Window:
    """A named IQM window: the half-open pixel box ``box_px = (row_start, row_stop, col_start, col_stop)``.

    The box order is that of :func:`~vtcsuite.analysis.iqm.resolve_window` (rows first), so
    ``iqm(image, window=w.box_px)`` is the window's IQM. Construct windows with
    :func:`grid_windows` or :func:`box_windows`, which check them against the frame.
    """

    name: str
    box_px: tuple

    @property
    def centre_px(self) -> tuple:
        """``(col, row)``: continuous image coordinates (px) of the box centre, ``((c0 + c1)/2, (r0 + r1)/2)``."""
        r0, r1, c0, c1 = self.box_px
        return 0.5 * (c0 + c1), 0.5 * (r0 + r1)

    @property
    def size_px(self) -> tuple:
        """``(width, height)`` of the box in px."""
        r0, r1, c0, c1 = self.box_px
        return c1 - c0, r1 - r0


def check_offsets(Lc, Lr):
    for key, val in (("Lc", Lc), ("Lr", Lr)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 0:
            raise ValueError(f"{key} must be a non-negative integer (px), got {key}={val!r}")
    return int(Lc), int(Lr)


def check_frame(width_px, height_px):
    for key, val in (("width_px", width_px), ("height_px", height_px)):
        if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < 1:
            raise ValueError(f"{key} must be a positive integer, got {key}={val!r}")
    return int(width_px), int(height_px)


def check_window(window: Window, width_px: int, height_px: int, *, Lc: int, Lr: int) -> Window:
    """Refuse a window that cannot be measured in a ``width_px`` x ``height_px`` frame.

    A window must be non-empty, at least ``(2 Lr + 1)`` rows by ``(2 Lc + 1)`` columns (it must hold
    one full set of the IQM's offsets: a smaller box averages fewer pixels than the offsets span,
    and its IQM is dominated by which few texture features it happens to hold), and its box *plus
    the offsets* must stay inside the frame.

    Why inside the frame: Eq. 3 compares every pixel of the window with its neighbours up to
    ``Lc`` columns and ``Lr`` rows away. Outside the frame there is no image: padding it (zeros,
    mirror, wrap) adds differences that are not the scene's defocus, and dropping the missing
    terms changes the set of terms, and the normaliser, of the border pixels only. Either would
    make a border window's IQM, and so its relative rate, differ from an interior window's for a
    reason that is not the blur. The suite's IQM (:func:`~vtcsuite.analysis.iqm.iqm`) never wraps
    or pads; this check says so before any frame is read.

    Returns the window; raises ``ValueError`` naming the window, its box, the frame size and by
    how many px, on which side, it fails.
    """
    Lc, Lr = check_offsets(Lc, Lr)
    W, H = check_frame(width_px, height_px)
    r0, r1, c0, c1 = window.box_px
    where = (f"window {window.name!r} (rows [{r0}, {r1}) x cols [{c0}, {c1}), frame {W}x{H} px (width x height), "
             f"offsets Lc={Lc}, Lr={Lr})")
    if r1 <= r0 or c1 <= c0:
        raise ValueError(f"{where} is empty: it has {r1 - r0} rows and {c1 - c0} columns")
    h_min, w_min = 2 * Lr + 1, 2 * Lc + 1
    if r1 - r0 < h_min or c1 - c0 < w_min:
        raise ValueError(f"{where} is {c1 - c0}x{r1 - r0} px, smaller than one set of offsets "
                         f"{w_min}x{h_min} px (2Lc+1 x 2Lr+1): short by {max(0, w_min - (c1 - c0))} columns, "
                         f"{max(0, h_min - (r1 - r0))} rows")
    over = {"top": Lr - r0, "bottom": r1 + Lr - H, "left": Lc - c0, "right": c1 + Lc - W}
    over = {k: v for k, v in over.items() if v > 0}
    if over:
        detail = ", ".join(f"{v} px past the {k} edge" for k, v in over.items())
        raise ValueError(f"{where}: the window plus its offsets leaves the frame, {detail}")
    return window


def _count(v, key):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"grid {key} must be a positive integer, got {key}={v!r}")
    return int(v)


def grid_windows(width_px: int, height_px: int, grid=(3, 3), *, Lc: int, Lr: int, margin_px=None) -> list:
    """An ``n_cols`` x ``n_rows`` grid of windows tiling the frame inside a margin.

    Parameters
    ----------
    width_px, height_px : int
        Frame size (px).
    grid : (int, int)
        ``(n_cols, n_rows)``: windows across (columns) and down (rows), each a positive integer.
    Lc, Lr : int
        The IQM offsets (px, columns and rows).
    margin_px : None, int or (int, int), optional
        Border left out on each side: one number for all sides, or ``(columns, rows)``. Default
        ``(Lc, Lr)``: the largest inner area whose windows' offsets stay inside the frame (see
        :func:`check_window` for why they must).

    Returns
    -------
    list of Window
        Row-major (top row first, left to right), named ``"r{row}c{col}"`` from ``"r0c0"``. The
        inner area ``[mc, W - mc) x [mr, H - mr)`` is split at ``mc + floor(i * inner_w / n_cols)``
        (likewise rows): the windows tile it without overlap and their widths (heights) differ by at
        most 1 px.

    Raises
    ------
    ValueError
        For non-integer or non-positive counts or margins, an empty inner area, or a window (named)
        that :func:`check_window` refuses: too small for the offsets (a grid too fine), or leaving
        the frame with its offsets (a margin smaller than the offsets).
    """
    W, H = check_frame(width_px, height_px)
    Lc, Lr = check_offsets(Lc, Lr)
    try:
        n_cols, n_rows = grid
    except (TypeError, ValueError):
        raise ValueError(f"grid must be (n_cols, n_rows), got grid={grid!r}") from None
    n_cols, n_rows = _count(n_cols, "n_cols"), _count(n_rows, "n_rows")
    if margin_px is None:
        mc, mr = Lc, Lr
    else:
        try:
            mc, mr = (margin_px, margin_px) if np.ndim(margin_px) == 0 else tuple(margin_px)
        except (TypeError, ValueError):
            raise ValueError(f"margin_px must be an integer or (columns, rows), got margin_px={margin_px!r}") from None
        for key, v in (("columns", mc), ("rows", mr)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"margin_px ({key}) must be a non-negative integer (px), got margin_px={margin_px!r}")
        mc, mr = int(mc), int(mr)
    inner_w, inner_h = W - 2 * mc, H - 2 * mr
    if inner_w < 1 or inner_h < 1:
        raise ValueError(f"margin_px = ({mc}, {mr}) (columns, rows) leaves no inner area in a {W}x{H} px frame "
                         f"({inner_w}x{inner_h} px)")
    c_edges = [mc + (i * inner_w) // n_cols for i in range(n_cols + 1)]
    r_edges = [mr + (j * inner_h) // n_rows for j in range(n_rows + 1)]
    out = []
    for j in range(n_rows):
        for i in range(n_cols):
            w = Window(f"r{j}c{i}", (r_edges[j], r_edges[j + 1], c_edges[i], c_edges[i + 1]))
            try:
                check_window(w, W, H, Lc=Lc, Lr=Lr)
            except ValueError as exc:
                raise ValueError(f"grid (n_cols, n_rows) = ({n_cols}, {n_rows}) with margin_px = ({mc}, {mr}): "
                                 f"{exc}") from None
            out.append(w)
    return out


def box_windows(boxes, width_px: int, height_px: int, *, Lc: int, Lr: int) -> list:
    """Windows from a user's list of ``[x0, y0, x1, y1]`` pixel boxes (x = column; half-open).

    The spec form: columns ``[x0, x1)``, rows ``[y0, y1)``, integer pixel indices. The windows are
    named ``"w0"``, ``"w1"``, ... in list order and checked with :func:`check_window`.
    ``ValueError`` (naming the window, its box, the frame size and the failure) for a box that is
    not four integers, is empty, is smaller than the offsets, or leaves the frame with its offsets.
    """
    W, H = check_frame(width_px, height_px)
    Lc, Lr = check_offsets(Lc, Lr)
    if isinstance(boxes, (str, bytes)) or not isinstance(boxes, Sequence) and not isinstance(boxes, np.ndarray):
        # ValueError, as for every bad input of a spec: the command line reports it as one line, exit 2
        raise ValueError(f"boxes must be a list of [x0, y0, x1, y1] boxes, got {boxes!r}")  # noqa: TRY004
    if len(boxes) == 0:
        raise ValueError("boxes is empty: give at least one [x0, y0, x1, y1] box")
    out = []
    for n, b in enumerate(boxes):
        vals = list(b) if isinstance(b, (Sequence, np.ndarray)) and not isinstance(b, (str, bytes)) else None
        if vals is None or len(vals) != 4 or any(isinstance(v, bool) or not isinstance(v, (int, np.integer))
                                                 for v in vals):
            raise ValueError(f"window 'w{n}': box must be four integers [x0, y0, x1, y1] (px, half-open), got {b!r} "
                             f"(frame {W}x{H} px)")
        x0, y0, x1, y1 = (int(v) for v in vals)
        out.append(check_window(Window(f"w{n}", (y0, y1, x0, x1)), W, H, Lc=Lc, Lr=Lr))
    return out
