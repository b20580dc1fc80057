"""Renderer validation: knife-edge blur radius, geometry, and Mitsuba against the reference.

``vtcsuite validate-renderer --out reports/renderer`` writes ``knife_edge.csv``,
``iqm_bias.csv``, ``README.md`` and ``index.html`` there (the tests run the same functions at small sizes).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vtcsuite.analysis import iqm
from vtcsuite.render.mitsuba_renderer import build_scene, choose_variant, mitsuba_version, render_mitsuba, set_variant
from vtcsuite.render.reference import render_reference
from vtcsuite.reporting import Column, Report, Section, Table
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import TEXTURES, load_texture, texture_info

__all__ = ["disc_esf", "fit_disc_radius", "iqm_bias_summary", "iqm_bias_table", "knife_edge_image",
           "knife_edge_radius", "knife_edge_summary", "texture_table", "write_renderer_report"]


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

    variant = variant or choose_variant(spec.data["render"]["variant"])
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
    q = spec.data["iqm"]
    variant = choose_variant(spec.data["render"]["variant"])
    rows = []
    for R in distances_mm:
        ref = render_reference(spec, tex, R)
        iq_ref = iqm(ref, Lc=q["Lc"], Lr=q["Lr"], window=q["window_fraction"])
        for sampler in samplers:
            s2 = spec.with_overrides(sampler=sampler)
            for spp in spp_list:
                for seed in seeds:
                    img = render_mitsuba(s2, tex, R, seed=seed, spp=spp, variant=variant)
                    d = img.astype(np.float64) - ref
                    rows.append({
                        "range_mm": R, "sampler": sampler, "spp": spp, "seed": seed,
                        "iqm_bias": iqm(img, Lc=q["Lc"], Lr=q["Lr"], window=q["window_fraction"]) / iq_ref - 1,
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


def write_renderer_report(out_dir, *, spec_name: str = "paper", quick: bool = False) -> Path:
    """Run the validation on the paper spec and write ``knife_edge.csv``, ``iqm_bias.csv``,
    ``README.md`` and ``index.html`` (the same text as HTML) into ``out_dir``; return the README path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    base = load_spec(spec_name)
    variant = choose_variant(base.data["render"]["variant"])
    intro = [(f"Made by `vtcsuite validate-renderer --out {out_dir}`{' --quick' if quick else ''}; "
              f"Mitsuba {mitsuba_version()}, variant {variant}.")]

    # 0. Texture library.
    tx = base.texel
    view_mm = 2 * max(base.distances_mm) * math.tan(math.radians(0.5 * base.fov_x_deg))
    photo = texture_info("grass")  # the three photographs share their size
    n_photo, period_photo = photo["tile_texels"][0] // 2, photo["period_texels"]
    textures = Section("Texture library", [
        (f"Texel size on the plane: {tx['texel_mm']:.3f} mm, half the pixel footprint at the nearest distance "
        f"({min(base.distances_mm):.0f} mm: {tx['pixel_footprint_nearest_mm']:.3f} mm per pixel at "
        f"{base.width_px} px), so no texture is coarser than half a pixel anywhere on the path. "
        "beta: measured slope of the radially averaged amplitude spectrum (4/N to 1/4 cycles per texel)."),
        texture_table(tx["texel_mm"]),
        (f"The three photographs have only {n_photo} x {n_photo} pixels. Laid at the texel size above they span "
        f"{n_photo * tx['texel_mm']:.0f} mm, so they repeat (mirrored, seamless) every "
        f"{period_photo * tx['texel_mm']:.0f} mm; "
        f"at {max(base.distances_mm):.0f} mm the {view_mm:.0f} mm "
        "wide view holds about two periods. Laid once across that view instead, one photo pixel would cover "
        f"{view_mm / n_photo:.2f} mm, "
        f"{view_mm / n_photo / tx['pixel_footprint_nearest_mm']:.1f} "
        "camera pixels at the nearest distance: too coarse, the photo's own band limit would act as blur "
        "near R0. The weave and checker are periodic by design "
        f"({TEXTURES['weave'].period_texels} and {TEXTURES['checker'].period_texels} texels).")])

    # 1. Knife edge, two apertures (the spec's and half of it), at distances derived from the spec:
    # 1.25, 2 and 3 R0 and the far end of the path (250, 400, 600, 900 mm for the paper).
    ke = []
    width = max(8, base.width_px // 2) if quick else base.width_px
    R0, far = base.focus_distance_mm, max(base.distances_mm)
    for a in (0.5 * base.aperture_radius_mm, base.aperture_radius_mm):
        s = base.with_overrides(aperture_radius_mm=a, resolution=width)
        for R in (1.25 * R0, 2.0 * R0, 3.0 * R0, far):
            fit = knife_edge_radius(s, R, spp=64 if quick else 256)
            err = fit["sigma_px"] - fit["expected_px"]
            # tolerance: 0.1 px for small blurs (pixel-integration limit), else 2 % of the radius
            tol = KNIFE_TOL_PX if fit["expected_px"] < KNIFE_TOL_PX / KNIFE_TOL_REL else KNIFE_TOL_REL * fit["expected_px"]
            ke.append({"aperture_radius_mm": a, "range_mm": R, "expected_px": fit["expected_px"],
                       "measured_px": fit["sigma_px"], "error_px": err, "rel_error": err / fit["expected_px"],
                       "tolerance_px": tol, "edge_offset_px": fit["edge_px"] - fit["edge_expected_px"],
                       "pass": abs(err) <= tol})
    Table.from_records(ke).to_csv(out / "knife_edge.csv")

    # 2. IQM bias against the reference, spp and sampler.
    s = base.with_overrides(resolution=width)
    rows = iqm_bias_table(s, "noise_b100", (2.0 * R0, far), (16, 64) if quick else (16, 64, 256),
                          ("independent", "multijitter") if quick else ("independent", "stratified", "multijitter",
                                                                        "ldsampler"))
    Table.from_records(rows).to_csv(out / "iqm_bias.csv")
    report = Report(f"Renderer validation ({spec_name} spec)", intro=intro, sections=[
        textures,
        Section("Knife edge: blur-disc radius from the edge spread function", [knife_edge_summary(ke)]),
        Section(f"IQM bias of Mitsuba against the noise-free reference ({s.width_px}x{s.height_px}, "
                f"noise_b100, a = {s.aperture_radius_mm} mm)", [iqm_bias_summary(rows)])])
    return report.write(out, markdown_name="README.md", html_name="index.html")
