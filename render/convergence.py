"""Convergence-controlled Mitsuba rendering of one defocus frame (``render.spp = "auto"``).

:func:`render_until_converged` loads the frame's scene once (one kernel compilation) and renders it
in rounds: round ``j`` renders two independent images ``a_j``, ``b_j`` of ``render.spp_round``
samples each, with seeds from :func:`round_seeds` (deterministic: the spec seed, the texture, the
frame index, the round and the half). After every even number of rounds ``k`` it measures the IQM
(the spec's ``[iqm]`` offsets and window) of ``Y = (A + B)/2``, of ``A``, ``B`` (the means of the
``a``'s and ``b``'s) and of the four quarter images (the ``a``'s and ``b``'s of the even and of the odd rounds),
and estimates the remaining relative bias of the debiased IQM ``D = 2 IQM(Y) - (IQM(A) + IQM(B))/2``
with :func:`vtcsuite.analysis.convergence.iqm_budget_fit` and
:func:`~vtcsuite.analysis.convergence.remaining_bias` (the estimator and why it is used are there).
It stops when ``|e| < render.target_iqm_bias`` (converged) or when the next check, two rounds on,
would pass ``render.spp_max`` samples per pixel in all (not converged: the frame is flagged); with
``render.spp_stop_factor``, also from the second check on when the fit's exponent ``p`` projects
``spp (|e| / target)^(1/p)`` samples beyond ``spp_stop_factor x spp_max`` (flagged, ``stopped = projected``).

The frame stores ``Y``, ``Y_a = A`` and ``Y_b = B``, so the analysis reads it as any split-halves
frame. Memory: the running sums of the four quarters (four float64 images), not every round.
"""

from __future__ import annotations

import hashlib
import time

import numpy as np

from vtcsuite.analysis.convergence import budget_iqms, iqm_budget_fit, remaining_bias
from vtcsuite.analysis.iqm import iqm

from .mitsuba_renderer import build_scene, set_variant

__all__ = ["auto_header", "converge_rounds", "render_until_converged", "round_seeds"]


def round_seeds(spec_seed: int, texture: str, index: int, round_index: int) -> tuple:
    """``(seed_a, seed_b)`` of round ``round_index`` of frame ``index`` of ``texture``: independent
    per round and half, stable under texture-list changes (31-bit, as the sampler takes)."""
    out = []
    for half in ("a", "b"):
        h = hashlib.sha256(f"{spec_seed}:{texture}:{index}:auto-round:{round_index}:{half}".encode()).digest()
        out.append(int.from_bytes(h[:4], "little") & 0x7FFFFFFF)
    return tuple(out)


def _frame_iqm(img, q):
    return iqm(img, Lc=q.Lc, Lr=q.Lr, window=q.window_fraction)


def render_until_converged(spec, texture: np.ndarray, R_mm: float, *, texture_name: str, index: int, variant: str,
                           tiling=None, offset_mm=None, render_fn=None) -> tuple:
    """Render one frame in rounds until the debiased IQM's estimated bias is below target.

    Parameters
    ----------
    spec : Spec
        A defocus spec with ``render.spp = "auto"`` (its ``target_iqm_bias``, ``spp_max``,
        ``spp_round``, ``seed`` and ``[iqm]`` are used).
    texture : ndarray
        The source image; ``R_mm`` the plane's distance (mm); ``texture_name``, ``index``: the frame's
        identity, for the seeds; ``variant``: the Mitsuba variant; ``tiling``, ``offset_mm``: the
        texture placement (as :func:`vtcsuite.render.mitsuba_renderer.build_scene`).
    render_fn : callable, optional
        ``render_fn(seed) -> image`` replacing the Mitsuba render (tests: synthetic noise); then
        ``spp_round`` is taken as the samples per image.

    Returns
    -------
    ``(A, B, info)``: the two half images (float32) and ``info`` with ``spp`` (total used),
    ``spp_round`` (samples per image the sampler used), ``rounds``, ``converged`` (bool),
    ``iqm_bias_estimate`` (relative), ``iqm_bias_exponent``, ``exponent_source``, ``history``
    (per check: ``spp``, ``estimate``, ``exponent``, ``iqm_full`` = IQM(Y), ``iqm_debiased`` = D,
    ``iqm_debiased_se``: D's Monte Carlo standard error, from D of the even rounds against D of the
    odd rounds, ``|D_even - D_odd| / 2``, one degree of freedom; ``seconds`` since the start).
    """
    ren = spec.render
    q = spec.iqm
    if render_fn is None:
        mi = set_variant(variant)
        scene = mi.load_dict(build_scene(spec, texture, R_mm, variant=variant, seed=0, spp=ren.spp_round_resolved,
                                         tiling=tiling, offset_mm=offset_mm))
        r_used = int(scene.sensors()[0].sampler().sample_count())

        def render_fn(seed):
            img = np.array(mi.render(scene, seed=int(seed)), dtype=np.float32)
            return img[..., 0] if img.ndim == 3 else img
    else:
        r_used = ren.spp_round_resolved
    return converge_rounds(render_fn, ren, spp_round_used=r_used, iqm_fn=lambda img: _frame_iqm(img, q),
                           seeds=lambda k: round_seeds(int(ren.seed), texture_name, index, k))


def converge_rounds(render_fn, ren, *, spp_round_used: int, iqm_fn, seeds) -> tuple:
    """The round loop of :func:`render_until_converged`, for any renderer and criterion.

    ``render_fn(seed) -> image`` (any shape: luminance or RGB); ``ren``: the spec's render table
    (``target_iqm_bias``, ``spp_max``, ``spp_stop_factor`` resolved); ``spp_round_used``: the samples
    per image the sampler takes; ``seeds(k) -> (seed_a, seed_b)`` of round ``k``; ``iqm_fn(image32)
    -> float`` or a 1-D array (one IQM per analysis window): with an array the bias is estimated per
    element and the frame converges when every element's ``|e|`` is below target (``info`` then
    reports the worst element: ``iqm_bias_estimate``, ``iqm_bias_exponent``, and ``worst_window``, its
    index; ``history`` likewise, with ``estimates`` of every element). Returns ``(A, B, info)`` as
    :func:`render_until_converged`.
    """
    target, spp_max = ren.target_iqm_bias_resolved, ren.spp_max_resolved
    stop_factor = None if ren.spp_stop_factor is None else float(ren.spp_stop_factor)
    r_used = int(spp_round_used)
    t0 = time.perf_counter()
    # sums[i]: running sums of the quarter images A1 (a of even rounds), A2 (a, odd), B1, B2
    sums = [None] * 4
    history = []
    k = 0
    while True:
        for _ in range(2):  # checks come every two rounds (the quarters need an even k)
            for half, seed in enumerate(seeds(k)):
                img = render_fn(seed).astype(np.float64)
                i = 2 * half + k % 2
                sums[i] = img if sums[i] is None else sums[i] + img
            k += 1
        quarters = [s_ / (k // 2) for s_ in sums]
        A, B = 0.5 * (quarters[0] + quarters[1]), 0.5 * (quarters[2] + quarters[3])
        A32, B32 = A.astype(np.float32), B.astype(np.float32)
        Y32 = 0.5 * (A32 + B32)  # as render_frame stores Y (the mean of the stored halves)
        raw_y = iqm_fn(Y32)
        vector = np.ndim(raw_y) > 0
        i_y = np.atleast_1d(np.asarray(raw_y, dtype=float))
        i_a, i_b = (np.atleast_1d(np.asarray(iqm_fn(x), dtype=float)) for x in (A32, B32))
        i_q = [np.atleast_1d(np.asarray(iqm_fn(x), dtype=float)) for x in quarters]
        fits = [iqm_budget_fit(**budget_iqms([q_[w] for q_ in i_q], i_a[w], i_b[w], i_y[w])) for w in range(i_y.size)]
        es = np.array([remaining_bias(fit) for fit in fits], dtype=float)
        # the worst element (a non-finite estimate is the worst)
        w = int(np.argmax(np.where(np.isfinite(es), np.abs(es), np.inf)))
        fit, e = fits[w], float(es[w])
        spp = 2 * k * r_used
        # the Monte Carlo error of D: D of the even rounds against D of the odd rounds (each of n/2 samples)
        d_even = 2 * np.atleast_1d(iqm_fn(0.5 * (quarters[0] + quarters[2])))[w] - 0.5 * (i_q[0][w] + i_q[2][w])
        d_odd = 2 * np.atleast_1d(iqm_fn(0.5 * (quarters[1] + quarters[3])))[w] - 0.5 * (i_q[1][w] + i_q[3][w])
        history.append({"spp": spp, "estimate": e, "exponent": fit.exponent, "iqm_full": float(i_y[w]),
                        "iqm_debiased": float(2 * i_y[w] - 0.5 * (i_a[w] + i_b[w])),
                        "iqm_debiased_se": float(0.5 * abs(d_even - d_odd)), "seconds": time.perf_counter() - t0})
        if vector:
            history[-1].update({"worst_window": w, "estimates": [float(x) for x in es]})
        converged = bool(np.all(np.isfinite(es)) and np.all(np.abs(es) < target))
        # the samples the budget fit projects to reach the target (the bias falls as spp^-p)
        p = float(fit.exponent)
        projected = (spp * (abs(e) / target) ** (1.0 / p) if (not converged and np.isfinite(e) and p > 0)
                     else float(spp) if converged else float("inf"))
        history[-1]["projected_spp"] = projected
        hopeless = stop_factor is not None and k >= 4 and projected > stop_factor * spp_max
        if converged or hopeless or 2 * (k + 2) * r_used > spp_max:
            break
    info = {"spp": spp, "spp_round": r_used, "rounds": k, "converged": bool(converged),
            "stopped": "converged" if converged else "projected" if hopeless else "spp_max", "stop_factor": stop_factor,
            "projected_spp": float(projected),
            "iqm_bias_estimate": float(e), "iqm_bias_exponent": float(fit.exponent),
            "exponent_source": fit.exponent_source, "target_iqm_bias": float(target), "spp_max": int(spp_max),
            "history": history, "seconds": time.perf_counter() - t0}
    if vector:
        info["worst_window"] = w
    return A32, B32, info


def auto_header(info: dict) -> dict:
    """The frame-header attributes of a convergence-controlled frame (see :func:`render_until_converged`)."""
    return {"spp": int(info["spp"]), "spp_requested": "auto", "spp_round": int(info["spp_round"]),
            "spp_max": int(info["spp_max"]), "target_iqm_bias": float(info["target_iqm_bias"]),
            "iqm_bias_estimate": float(info["iqm_bias_estimate"]),
            "iqm_bias_exponent": float(info["iqm_bias_exponent"]), "converged": int(info["converged"]),
            "rounds": int(info["rounds"]), **({"stopped": info["stopped"], "projected_spp": float(info["projected_spp"])}
                                              if info.get("stop_factor") is not None else {})}
