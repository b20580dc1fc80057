"""Renderer validation: knife-edge blur radius, geometry, and Mitsuba against the reference.

``vtcsuite validate-renderer --out reports/renderer`` writes ``knife_edge.csv``, ``iqm_bias.csv``,
``metrics.json``, the summary figure, ``README.md`` and ``index.html`` there (the tests run the same functions at
small sizes). The renders are made once (:func:`measure_renderer`); every section of :data:`DEFINITION` computes
from them (pure) and formats its text from its result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vtcsuite.analysis import iqm
from vtcsuite.render.mitsuba_renderer import build_scene, choose_variant, mitsuba_version, render_mitsuba, set_variant
from vtcsuite.render.reference import render_reference
from vtcsuite.reporting import (
    ALL,
    Column,
    KeyResult,
    ReportDefinition,
    ReportSection,
    Table,
    new_figure,
    save_figure,
    write_metrics,
    write_report,
)
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import TEXTURES, load_texture, texture_info

__all__ = [
    "DEFINITION",
    "RendererContext",
    "disc_esf",
    "fit_disc_radius",
    "iqm_bias_by_sampler",
    "iqm_bias_result",
    "iqm_bias_summary",
    "iqm_bias_table",
    "knife_edge_image",
    "knife_edge_radius",
    "knife_edge_rows",
    "knife_edge_summary",
    "knife_tolerance_px",
    "measure_renderer",
    "texture_library",
    "texture_table",
    "write_renderer_report",
]


#: Knife-edge tolerance: 0.1 px absolute below 5 px of blur (pixel integration), else 2 % of the radius.
KNIFE_TOL_PX = 0.1
KNIFE_TOL_REL = 0.02


def disc_esf(s):
    """Edge spread function of a unit uniform disc at signed distance ``s`` (in radii)."""
    s = np.clip(s, -1.0, 1.0)
    return 0.5 + (s * np.sqrt(1 - s * s) + np.arcsin(s)) / np.pi


def _model(x, sigma, x0, lo, hi, sub=32):
    u = (np.arange(sub) + 0.5) / sub - 0.5
    xs = x[:, None] + u[None, :]  # pixel box integration
    if sigma < 1e-6:
        e = (xs >= x0).astype(float)
    else:
        e = disc_esf((xs - x0) / sigma)
    return lo + (hi - lo) * e.mean(axis=1)


def fit_disc_radius(profile: np.ndarray) -> dict:
    """Fit a pixel-integrated disc ESF to a 1-D edge profile (pixel centres at 0.5, 1.5, ...)."""
    from scipy.optimize import least_squares

    y = np.asarray(profile, dtype=float)
    x = np.arange(y.size) + 0.5
    lo, hi = np.percentile(y, 2), np.percentile(y, 98)
    x0 = x[np.argmin(np.abs(y - 0.5 * (lo + hi)))]
    width = np.sum((y > lo + 0.1 * (hi - lo)) & (y < hi - 0.1 * (hi - lo)))
    r = least_squares(lambda p: _model(x, abs(p[0]), p[1], p[2], p[3]) - y,
                      [max(width / 1.6, 0.3), x0, lo, hi], x_scale="jac")
    return {"sigma_px": abs(float(r.x[0])), "edge_px": float(r.x[1]), "rms_residual": float(np.sqrt(np.mean(r.fun**2)))}


def knife_edge_image(spec, R_mm: float, *, spp: int = 64, seed: int = 0, variant: str | None = None):
    """Mitsuba image of an emissive half-plane (x >= 0 in camera space) at distance ``R_mm``."""

    variant = variant or choose_variant(spec.render.variant)
    mi = set_variant(variant)
    d = build_scene(spec, np.ones((4, 4), np.float32), R_mm, variant=variant, seed=seed, spp=spp)
    L = 0.5 * spec.size_mm * 1e-3
    # Replace the plane by a sharp-edged half-plane: x in [0, L], y in [-L, L].
    d["plane"]["to_world"] = (mi.ScalarTransform4f().translate([0.5 * L, 0, R_mm * 1e-3])
                              @ mi.ScalarTransform4f().scale([0.5 * L, L, 1])
                              @ mi.ScalarTransform4f().rotate([0, 1, 0], 180))
    d["plane"]["emitter"]["radiance"] = 1.0
    img = np.array(mi.render(mi.load_dict(d), seed=seed), dtype=np.float64)
    return img[..., 0] if img.ndim == 3 else img


def knife_edge_radius(spec, R_mm: float, **kw) -> dict:
    img = knife_edge_image(spec, R_mm, **kw)
    h = img.shape[0]
    band = img[h // 4: 3 * h // 4]  # central rows, away from the plane's top and bottom edges
    fit = fit_disc_radius(band.mean(axis=0))
    fit["expected_px"] = float(spec.blur_radius_px(R_mm))
    fit["edge_expected_px"] = 0.5 * spec.width_px  # chief ray of x = 0 hits the image centre
    return fit


def iqm_bias_table(spec, texture: str, distances_mm, spp_list, samplers, *, seeds=(11,)) -> list:
    """Mitsuba IQM / reference IQM - 1, mean and RMS pixel difference (render times: benchmarks/bench_render.py, not this deterministic report)."""


    tex = load_texture(texture)
    q = spec.iqm
    variant = choose_variant(spec.render.variant)
    rows = []
    for R in distances_mm:
        ref = render_reference(spec, tex, R)
        iq_ref = iqm(ref, Lc=q.Lc, Lr=q.Lr, window=q.window_fraction)
        for sampler in samplers:
            s2 = spec.with_overrides(sampler=sampler)
            for spp in spp_list:
                for seed in seeds:
                    img = render_mitsuba(s2, tex, R, seed=seed, spp=spp, variant=variant)
                    d = img.astype(np.float64) - ref
                    rows.append({
                        "range_mm": R, "sampler": sampler, "spp": spp, "seed": seed,
                        "iqm_bias": iqm(img, Lc=q.Lc, Lr=q.Lr, window=q.window_fraction) / iq_ref - 1,
                        "mean_diff": float(d.mean()), "mean_diff_stderr": float(d.std() / math.sqrt(d.size)),
                        "rms_diff": float(np.sqrt(np.mean(d**2))),
                        "blur_radius_px": float(spec.blur_radius_px(R)),
                    })
    return rows


def _f(spec):
    return lambda v: format(v, spec)


def texture_table(texel_mm: float) -> Table:
    """The texture library: kind, family, measured beta, tile and content period at ``texel_mm``."""
    rows = [{"name": name, **texture_info(name)} for name in TEXTURES]
    return Table([Column("name", align="left"), Column("kind", align="left"), Column("family", align="left"),
                  Column("beta", fmt=_f(".2f")), Column("tile (texels)", key=lambda r: r["tile_texels"][0], fmt=str),
                  Column("content period (mm)", key=lambda r: r["period_texels"] * texel_mm, fmt=_f(".0f")),
                  Column("source", align="left")], rows)


def knife_edge_summary(ke) -> Table:
    """The knife-edge rows (as in ``knife_edge.csv``) for the README."""
    return Table([Column("a (mm)", key="aperture_radius_mm", fmt=_f(".0f")),
                  Column("R (mm)", key="range_mm", fmt=_f(".0f")),
                  Column("thin lens (px)", key="expected_px", fmt=_f(".3f")),
                  Column("measured (px)", key="measured_px", fmt=_f(".3f")),
                  Column("error (px)", key="error_px", fmt=_f("+.3f")),
                  Column("error (%)", key=lambda r: 100 * r["rel_error"], fmt=_f("+.2f")),
                  Column("tolerance (px)", key="tolerance_px", fmt=_f(".3f")),
                  Column("edge offset (px)", key="edge_offset_px", fmt=_f("+.3f")),
                  Column("pass", fmt=lambda v: "yes" if v else "NO", align="center")], ke)


def iqm_bias_summary(rows) -> Table:
    """The IQM-bias rows (as in ``iqm_bias.csv``) for the README."""
    return Table([Column("R (mm)", key="range_mm", fmt=_f(".0f")),
                  Column("sigma (px)", key="blur_radius_px", fmt=_f(".2f")),
                  Column("sampler", align="left"), Column("spp", fmt=str),
                  Column("IQM bias", key=lambda r: 100 * r["iqm_bias"], fmt=lambda v: f"{v:+.1f} %"),
                  Column("mean diff (stderr)", key=lambda r: f"{r['mean_diff']:+.1e} ({r['mean_diff_stderr']:.0e})"),
                  Column("RMS diff", key="rms_diff", fmt=_f(".2e"))], rows)


def knife_tolerance_px(expected_px: float) -> float:
    """The knife-edge tolerance on a thin-lens radius ``expected_px``: :data:`KNIFE_TOL_PX` below
    ``KNIFE_TOL_PX / KNIFE_TOL_REL`` px (the pixel-integration limit), else :data:`KNIFE_TOL_REL` of the radius."""
    return KNIFE_TOL_PX if expected_px < KNIFE_TOL_PX / KNIFE_TOL_REL else KNIFE_TOL_REL * expected_px


def knife_edge_rows(fits) -> list:
    """Rows of ``knife_edge.csv`` from ``(aperture_radius_mm, range_mm, fit)`` triples (``fit`` of
    :func:`knife_edge_radius`): error, relative error, tolerance and the pass flag."""
    rows = []
    for a, R, fit in fits:
        err = fit["sigma_px"] - fit["expected_px"]
        tol = knife_tolerance_px(fit["expected_px"])
        rows.append({"aperture_radius_mm": a, "range_mm": R, "expected_px": fit["expected_px"],
                     "measured_px": fit["sigma_px"], "error_px": err, "rel_error": err / fit["expected_px"],
                     "tolerance_px": tol, "edge_offset_px": fit["edge_px"] - fit["edge_expected_px"],
                     "pass": abs(err) <= tol})
    return rows


#: A mean pixel difference of Mitsuba against the reference within this many standard errors counts as unbiased.
Z_MAX = 4.0


def iqm_bias_by_sampler(rows) -> dict:
    """Per sampler: the IQM bias per distance and spp, its rank (1: lowest mean bias at the highest spp)."""
    spp_top = max(r["spp"] for r in rows)
    out = {}
    for sampler in dict.fromkeys(r["sampler"] for r in rows):
        sub = [r for r in rows if r["sampler"] == sampler]
        by_range = {f"{R:g}": {str(r["spp"]): r["iqm_bias"] for r in sub if r["range_mm"] == R}
                    for R in dict.fromkeys(r["range_mm"] for r in sub)}
        top = [r["iqm_bias"] for r in sub if r["spp"] == spp_top]
        out[sampler] = {"iqm_bias": by_range, "mean_bias_top_spp": float(np.mean(top))}
    ranked = sorted(out, key=lambda k: out[k]["mean_bias_top_spp"])
    for k in out:
        out[k]["rank"] = ranked.index(k) + 1
    return out


def iqm_bias_result(rows, spec) -> dict:
    """The IQM-bias section's result: the rows, the per-sampler view, the mean-difference check and the
    frame size and aperture of ``spec`` (the spec the rows were rendered with)."""
    z = [abs(r["mean_diff"]) / r["mean_diff_stderr"] for r in rows]
    return {"rows": rows, "by_sampler": iqm_bias_by_sampler(rows), "spp": sorted({r["spp"] for r in rows}),
            "ranges_mm": sorted({r["range_mm"] for r in rows}), "z_max": Z_MAX, "max_abs_z": float(max(z)),
            "n_unbiased": int(sum(v <= Z_MAX for v in z)), "n": len(rows), "texture": IQM_TEXTURE,
            "width_px": spec.width_px, "height_px": spec.height_px, "aperture_radius_mm": spec.aperture_radius_mm}


def texture_library(spec) -> dict:
    """The numbers of the texture-library section: texel and pixel footprint, the photographs' size and period."""
    tx = spec.texel
    view_mm = 2 * max(spec.distances_mm) * math.tan(math.radians(0.5 * spec.fov_x_deg))
    photo = texture_info("grass")  # the three photographs share their size
    rows = [{"name": name, **texture_info(name)} for name in TEXTURES]
    return {"texel_mm": tx["texel_mm"], "pixel_footprint_nearest_mm": tx["pixel_footprint_nearest_mm"],
            "nearest_mm": min(spec.distances_mm), "farthest_mm": max(spec.distances_mm), "width_px": spec.width_px,
            "view_mm": view_mm, "photo_px": photo["tile_texels"][0] // 2, "photo_period_texels": photo["period_texels"],
            "periodic_texels": {k: TEXTURES[k].period_texels for k in ("weave", "checker")}, "rows": rows}


def _texture_metrics(res: dict) -> dict:
    return {**{k: v for k, v in res.items() if k != "rows"},
            "beta": {r["name"]: r["beta"] for r in res["rows"]}}


@dataclass(frozen=True)
class RendererContext:
    """What the renderer-validation sections read: the spec validated (at the report's width), its name,
    the quick flag, and the Mitsuba version and variant that rendered."""

    spec: object
    spec_name: str
    quick: bool
    mitsuba: str
    variant: str


def measure_renderer(base, *, quick: bool = False) -> dict:
    """Render what the report measures: the knife-edge fits at two apertures (the spec's and half of it) and
    four distances derived from the spec (1.25, 2 and 3 R0 and the far end of the path: 250, 400, 600,
    900 mm for the paper), and the IQM-bias rows against the reference."""
    width = max(8, base.width_px // 2) if quick else base.width_px
    R0, far = base.focus_distance_mm, max(base.distances_mm)
    fits = []
    for a in (0.5 * base.aperture_radius_mm, base.aperture_radius_mm):
        s = base.with_overrides(aperture_radius_mm=a, resolution=width)
        for R in (1.25 * R0, 2.0 * R0, 3.0 * R0, far):
            fits.append((a, R, knife_edge_radius(s, R, spp=64 if quick else 256)))
    s = base.with_overrides(resolution=width)
    rows = iqm_bias_table(s, IQM_TEXTURE, (2.0 * R0, far), (16, 64) if quick else (16, 64, 256),
                          ("independent", "multijitter") if quick else ("independent", "stratified", "multijitter",
                                                                        "ldsampler"))
    return {"knife_fits": fits, "iqm_rows": rows, "iqm_spec": s}


#: The texture of the IQM-bias study.
IQM_TEXTURE = "noise_b100"


# -- text ----------------------------------------------------------------------------------------
def _texture_format(res: dict, ctx) -> list:
    return [(f"Texel size on the plane: {res['texel_mm']:.3f} mm, half the pixel footprint at the nearest distance "
             f"({res['nearest_mm']:.0f} mm: {res['pixel_footprint_nearest_mm']:.3f} mm per pixel at "
             f"{res['width_px']} px), so no texture is coarser than half a pixel anywhere on the path. "
             "beta: measured slope of the radially averaged amplitude spectrum (4/N to 1/4 cycles per texel)."),
            texture_table(res["texel_mm"])]


def _photo_format(res: dict, ctx) -> list:
    n, tx, view = res["photo_px"], res["texel_mm"], res["view_mm"]
    return [(f"The three photographs have only {n} x {n} pixels. Laid at the texel size above they span "
             f"{n * tx:.0f} mm, so they repeat (mirrored, seamless) every {res['photo_period_texels'] * tx:.0f} mm; "
             f"at {res['farthest_mm']:.0f} mm the {view:.0f} mm "
             "wide view holds about two periods. Laid once across that view instead, one photo pixel would cover "
             f"{view / n:.2f} mm, {view / n / res['pixel_footprint_nearest_mm']:.1f} "
             "camera pixels at the nearest distance: too coarse, the photo's own band limit would act as blur "
             "near R0. The weave and checker are periodic by design "
             f"({res['periodic_texels']['weave']} and {res['periodic_texels']['checker']} texels).")]


def _knife_key_results(rows, ctx) -> list:
    n_pass = sum(r["pass"] for r in rows)
    worst = max(rows, key=lambda r: abs(r["error_px"]))
    worst_rel = max(rows, key=lambda r: abs(r["rel_error"]))
    edge = max(abs(r["edge_offset_px"]) for r in rows)
    verdict = "within tolerance" if n_pass == len(rows) else f"out of tolerance at {len(rows) - n_pass}"
    return [KeyResult(f"knife-edge blur-disc radius against the thin lens: within tolerance at {n_pass} of {len(rows)} "
                      f"(aperture, distance) pairs; largest error {worst['error_px']:+.3f} px, largest relative error "
                      f"{100 * worst_rel['rel_error']:+.2f} %; edge within {edge:.3f} px of the chief ray", verdict)]


def _knife_format(rows, ctx) -> list:
    return [f"Tolerance: {KNIFE_TOL_PX:g} px below {KNIFE_TOL_PX / KNIFE_TOL_REL:g} px of blur (pixel integration), "
            f"else {100 * KNIFE_TOL_REL:g} % of the radius. Data: [knife_edge.csv](knife_edge.csv).",
            knife_edge_summary(rows)]


def _ordinal(k: int) -> str:
    return {1: "lowest", 2: "2nd lowest", 3: "3rd lowest"}.get(k, f"{k}th lowest")


def _iqm_key_results(res: dict, ctx) -> list:
    spp = "/".join(str(v) for v in res["spp"])
    n_s = len(res["by_sampler"])
    out = [KeyResult(f"mean pixel difference of Mitsuba against the noise-free reference within {res['z_max']:g} "
                     f"standard errors in {res['n_unbiased']} of {res['n']} renders (largest {res['max_abs_z']:.1f})",
                     "unbiased" if res["n_unbiased"] == res["n"] else f"biased in {res['n'] - res['n_unbiased']}")]
    for sampler, v in res["by_sampler"].items():
        per_range = "; ".join(f"{'/'.join(f'{100 * b:+.1f}' for b in by.values())} % at {R} mm"
                              for R, by in v["iqm_bias"].items())
        out.append(KeyResult(f"IQM bias of {sampler} at {spp} spp: {per_range}",
                             f"{_ordinal(v['rank'])} of {n_s} samplers"))
    return out


def _iqm_format(res: dict, ctx) -> list:
    return [f"Mitsuba IQM / reference IQM - 1 ({res['width_px']}x{res['height_px']} px, {res['texture']}, a = "
            f"{res['aperture_radius_mm']} mm); mean and RMS pixel difference against the reference. "
            "Data: [iqm_bias.csv](iqm_bias.csv).", iqm_bias_summary(res["rows"])]


def _overview_format(res: dict, ctx) -> list:
    return []  # the summary figure only: shown under Key results


def _overview_figure(res: dict, ctx, out: Path):
    ke, iq = res["knife_edge"], res["iqm"]
    fig = new_figure(figsize=(10, 3.6), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    x = np.linspace(0, 1.05 * max(r["expected_px"] for r in ke), 200)
    tol = np.array([knife_tolerance_px(v) for v in x])
    ax1.fill_between(x, -tol, tol, color="0.9", label="tolerance")
    for a in dict.fromkeys(r["aperture_radius_mm"] for r in ke):
        sub = [r for r in ke if r["aperture_radius_mm"] == a]
        ax1.plot([r["expected_px"] for r in sub], [r["error_px"] for r in sub], "o-", label=f"a = {a:g} mm")
    ax1.axhline(0, color="k", lw=0.6)
    ax1.set_xlabel("thin-lens blur radius (px)")
    ax1.set_ylabel("measured - thin lens (px)")
    ax1.set_title("knife edge", fontsize=10)
    ax1.legend(fontsize=8)
    ax1.grid(alpha=0.3)
    for k, sampler in enumerate(iq["by_sampler"]):
        for R, ls in zip(iq["ranges_mm"], ("-", "--")):
            sub = [r for r in iq["rows"] if r["sampler"] == sampler and r["range_mm"] == R]
            ax2.loglog([r["spp"] for r in sub], [100 * r["iqm_bias"] for r in sub], ls, marker="o", ms=3,
                       color=f"C{k}", label=sampler if ls == "-" else None)
    ax2.set_xticks(iq["spp"], [str(v) for v in iq["spp"]])
    ax2.xaxis.set_minor_formatter("")
    for R, ls in zip(iq["ranges_mm"], ("-", "--")):
        ax2.plot([], [], ls, color="0.4", label=f"R = {R:g} mm")
    ax2.set_xlabel("samples per pixel")
    ax2.set_ylabel("IQM bias (%)")
    ax2.set_title(f"IQM bias against the reference ({IQM_TEXTURE})", fontsize=10)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3, which="both")
    save_figure(fig, out / SUMMARY_FIGURE, dpi=90)


SUMMARY_FIGURE = "renderer_summary.png"

DEFINITION = ReportDefinition(
    name="renderer",
    title="Renderer validation",
    sections=(
        ReportSection(key="textures", title="Texture library",
                      compute=lambda inputs, ctx, results: texture_library(ctx.spec), format=_texture_format,
                      metrics=_texture_metrics),
        ReportSection(key="knife_edge", title="Knife edge: blur-disc radius from the edge spread function",
                      compute=lambda inputs, ctx, results: knife_edge_rows(inputs["knife_fits"]), format=_knife_format,
                      metrics=lambda rows: {"rows": rows, "n_pass": int(sum(r["pass"] for r in rows)), "n": len(rows)},
                      key_results=_knife_key_results),
        ReportSection(key="iqm_bias", title="IQM bias of Mitsuba against the noise-free reference",
                      compute=lambda inputs, ctx, results: iqm_bias_result(inputs["iqm_rows"], inputs["iqm_spec"]), format=_iqm_format,
                      metrics=ALL, key_results=_iqm_key_results),
        ReportSection(key="overview", title="Summary figure",
                      compute=lambda inputs, ctx, results: {"knife_edge": results["knife_edge"],
                                                            "iqm": results["iqm_bias"]},
                      format=_overview_format, metrics=None, figures=_overview_figure),
        ReportSection(key="photographs", title="Why the photographs repeat",
                      compute=lambda inputs, ctx, results: results["textures"], format=_photo_format, metrics=None,
                      collapsed=True),
    ),
    order=("overview", "knife_edge", "iqm_bias", "textures", "photographs"),
    summary_figure=SUMMARY_FIGURE,
    summary_alt="knife-edge radius error against tolerance, and IQM bias against samples per pixel per sampler",
)


def write_renderer_report(out_dir, *, spec_name: str = "paper", quick: bool = False) -> Path:
    """Run the validation on the paper spec and write ``knife_edge.csv``, ``iqm_bias.csv``, ``metrics.json``,
    the summary figure, ``README.md`` and ``index.html`` (the same text as HTML) into ``out_dir``; return the
    README path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = load_spec(spec_name)
    ctx = RendererContext(base, spec_name, quick, mitsuba_version(), choose_variant(base.render.variant))
    inputs = measure_renderer(base, quick=quick)
    results = DEFINITION.compute(inputs, ctx, out_dir=out)
    Table.from_records(results["knife_edge"]).to_csv(out / "knife_edge.csv")
    Table.from_records(results["iqm_bias"]["rows"]).to_csv(out / "iqm_bias.csv")
    write_metrics(out / "metrics.json", DEFINITION.metrics(results))
    command = f"vtcsuite validate-renderer --out {out_dir}{' --quick' if quick else ''}"
    intro = [f"Made by `{command}`; Mitsuba {ctx.mitsuba}, variant {ctx.variant}."]
    report = DEFINITION.report(results, ctx, intro=intro)
    report.title = f"Renderer validation ({spec_name} spec)"
    return write_report(DEFINITION, report, out, markdown_name="README.md", command=command)
