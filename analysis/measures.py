"""Any focus measure's series over a dataset's frames, its exponent, and the ranking of measures.

One path for every measure of :data:`vtcsuite.analysis.focus.FOCUS_MEASURES`, built-in or a user's
plug-in: :func:`frame_series` evaluates it on every frame (and, for Mitsuba frames rendered as two
half-budget images A and B, gives the *debiased* value ``2 M((A+B)/2) - (M(A) + M(B)) / 2``, the
IQM's estimator), :func:`power_law_exponent` fits ``M ~ sigma^s``, and :func:`rank_measures` orders
measures by how well their relative rate tracks the VTC. The cue metrics themselves are those of
:mod:`vtcsuite.analysis.pipeline` (:func:`~vtcsuite.analysis.pipeline.series_cues`).

A plug-in that raises, or returns a non-finite value on a frame, is stopped with a
:class:`~vtcsuite.errors.PluginError` naming the measure and the frame; nothing has been written at
that point (the analysis writes its files only when every series is complete).
"""

from __future__ import annotations

from typing import Dict, Sequence

import numpy as np

from .focus import FOCUS_MEASURES, call_measure

__all__ = ["frame_series", "median_of", "measure_params", "power_law_exponent", "rank_measures", "resolve_measures"]


def resolve_measures(refs: Sequence[str] | None) -> list:
    """The :class:`~vtcsuite.registry.Plugin` of each measure reference (name or ``MODULE:FUNCTION``),
    the IQM first and no measure twice; checked (a bad plug-in is a :class:`PluginError` here, before
    any frame is read)."""
    names = ["iqm", *[r for r in (refs or ()) if r != "iqm"]]
    out, seen = [], set()
    for r in names:
        p = FOCUS_MEASURES.resolve(r)
        if p.name not in seen:
            seen.add(p.name)
            out.append(p)
    return out


def measure_params(measures, *, Lc: int, Lr: int) -> Dict[str, dict]:
    """Per measure name, the parameters the analysis passes: the IQM gets the spec's offsets ``Lc``,
    ``Lr``; every other measure (built-in or plug-in) runs at its own defaults."""
    return {m: ({"Lc": int(Lc), "Lr": int(Lr)} if m == "iqm" else {}) for m in measures}


def frame_series(frames, *, params: Dict[str, dict], window, measures=None, label: str = "frame"):
    """``(raw, debiased)``: per measure name, the array of ``M`` over ``frames`` (objects with
    ``has_halves``, ``load(channels)`` and, optionally, ``path``, as :class:`vtcsuite.datasets.Frame`).

    ``measures``: :class:`~vtcsuite.registry.Plugin` objects or names (default: the names of ``params``);
    ``params``: per name, the measure's parameters. ``debiased[m]`` is ``2 M(Y) - (M(Y_a) + M(Y_b)) / 2`` where every frame has
    its two halves, else ``None``.
    """
    plugins = [FOCUS_MEASURES.resolve(m) if isinstance(m, str) else m for m in (params if measures is None else measures)]
    raw = {p.name: np.empty(len(frames)) for p in plugins}
    deb = {p.name: np.empty(len(frames)) for p in plugins}
    halves = len(frames) > 0 and all(f.has_halves for f in frames)
    for i, f in enumerate(frames):
        where = f"{label} {getattr(f, 'path', i)}"
        if halves:
            ch = f.load(("Y", "Y_a", "Y_b"))
            for p in plugins:
                q = params.get(p.name, {})
                v = call_measure(p, ch["Y"], window=window, params=q, where=where)
                raw[p.name][i] = v
                deb[p.name][i] = 2 * v - 0.5 * (call_measure(p, ch["Y_a"], window=window, params=q, where=where + " (half A)")
                                                + call_measure(p, ch["Y_b"], window=window, params=q, where=where + " (half B)"))
        else:
            img = f.load()
            for p in plugins:
                raw[p.name][i] = call_measure(p, img, window=window, params=params.get(p.name), where=where)
    return raw, (deb if halves else None)


def median_of(values) -> float | None:
    """The median of the finite numbers among ``values`` (``None`` entries skipped), or None when there are none."""
    v = np.array([x for x in values if x is not None], float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def power_law_exponent(sigma_px, values, select) -> float | None:
    """Slope ``s`` of the least-squares line of ``log M`` on ``log sigma`` over the selected frames
    (``M ~ sigma^s``; negative for a measure that falls with the blur). ``None`` with fewer than two
    usable frames (positive, finite ``M`` and ``sigma``)."""
    sigma, v = np.asarray(sigma_px, float), np.asarray(values, float)
    with np.errstate(invalid="ignore"):
        ok = np.asarray(select, bool) & np.isfinite(v) & np.isfinite(sigma) & (v > 0) & (sigma > 0)
    if ok.sum() < 2 or np.ptp(np.log(sigma[ok])) == 0:
        return None
    return float(np.polyfit(np.log(sigma[ok]), np.log(v[ok]), 1)[0])


def rank_measures(per: Dict[str, dict], summary: Dict[str, dict], texture_key: str, summary_key: str,
                  track_max_err: float) -> dict:
    """``{"ranking", "best", "by_texture"}``: measures sorted by ``summary[m][summary_key]`` (the
    median over textures of the median ``|ratio - 1|``; ``None`` left out), and per texture the
    measure with the smallest ``per[m][tex][texture_key]`` and the measures within ``track_max_err``
    (best first)."""
    ranked = sorted((m for m in summary if summary[m][summary_key] is not None), key=lambda m: summary[m][summary_key])
    textures = list(next(iter(per.values()))) if per else []
    by_texture = {}
    for tex in textures:
        errs = {m: per[m][tex][texture_key] for m in per if per[m][tex][texture_key] is not None}
        best = min(errs, key=errs.get) if errs else None
        by_texture[tex] = {"measure": best, "abs_err": errs[best] if best else None,
                           "tracking": sorted((m for m, v in errs.items() if v <= track_max_err), key=errs.get)}
    return {"ranking": ranked, "best": ranked[0] if ranked else None, "by_texture": by_texture}
