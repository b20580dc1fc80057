"""The blur-to-offset margin below which the IQM-VTC link breaks (sets ``vtcsuite.imaging.BLUR_MARGIN``).

The IQM compares pixels up to ``Lc``, ``Lr`` apart (Eq. 3 of ``shared/seeds/000``). When the blur
radius ``sigma`` is small against those offsets, the IQM measures the texture at the offsets' scale
rather than the defocus, and the measured VTC ``IQM'/IQM`` stops tracking the theory. This script
measures where, with the noise-free reference renderer (nothing but the optics and the texture),
on the paper's camera geometry (R0 = 200 mm, 30 deg field of view) at 128 px, with the paper's IQM
offsets (Lc = 5, Lr = 4): a grid of distances (900 -> 250 mm, 10 mm steps) x aperture radii
(1.5 -> 48 mm, factors of sqrt 2), so that ``b = sigma / max(Lc, Lr)`` varies independently of R,
and two patches of each texture (the tile rolled by half its size: a second realisation).

Two views of the same frames, per texture, binned by ``b``:

* **path ratio**: along the path at one aperture, the measured VTC (``local_poly``, window 11,
  order 3, +-50 mm) over Eq. 1: what the analysis reports, frame by frame;
* **blur exponent**: at one distance, ``s = -d log IQM / d log sigma`` from neighbouring apertures
  (central differences in log a). The theoretical VTC does not depend on the aperture (Eq. A6), and
  neither do the texture content or the magnification at a fixed R: this is the blur's own share
  of the ratio, free of the content scatter that makes the path ratio of one realisation noisy.

Each cell is the median over the frames in the bin (all apertures, distances and patches),
normalised by the median over the large-blur band ``B_REF`` (2 <= b < 4: the largest blur of the
paper's spec is b = 3, at 900 mm); the margin of a texture is the lower edge of the lowest bin from
which every bin up to ``B_REF``'s top stays within ``TOL`` (20 %) of 1. Bins beyond b = 4 are shown
but not used: there the blur disc (diameter >= 40 px) is a third of the 128 px frame or more, and
the path ratio of one realisation departs again (a second, upper limit, outside the suite's specs).
3 minutes of CPU (9 min wall on 2 cores shared with other jobs). Result (2 patches): margins, exponent view,
noise_b100 0.75, oriented_b100 1.0, grass 0.75; path-ratio view noise_b100 0.75, oriented_b100 none (one
realisation scatters by +-20-30 %), grass 2.5 (its magnification term, not the offsets).

Run: .venv/bin/python benchmarks/validity_margin.py [--textures noise_b100,oriented_b100,grass]
"""

import argparse
import time

import numpy as np

from vtcsuite.analysis import iqm, vtc
from vtcsuite.analysis.derivatives import estimate_derivatives
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.spec import load_spec
from vtcsuite.scenes.textures import load_texture

APERTURES_MM = tuple(1.5 * 2 ** (k / 2) for k in range(11))  # 1.5 ... 48 mm
EDGES = (0.125, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 8.0, 16.0)  # bins of b = sigma / max(Lc, Lr)
B_REF = (2.0, 4.0)
TOL = 0.2


def grid(base, tex):
    """IQM on the (aperture, distance) grid; returns R (mm), t (s), R_dot, b and IQM, shape (n_a, n_R)."""
    q = base.data["iqm"]
    kin = np.array(base.kinematics())
    t, R, Rd = kin[:, 0], kin[:, 1], kin[:, 2]
    b, y = [], []
    for a in APERTURES_MM:
        spec = base.with_overrides({"camera.aperture_radius_mm": a})
        b.append([spec.blur_radius_px(r) / max(q["Lc"], q["Lr"]) for r in R])
        y.append([iqm(render_reference(spec, tex, r), Lc=q["Lc"], Lr=q["Lr"], window=q["window_fraction"]) for r in R])
    return R, t, Rd, np.array(b), np.array(y)


def path_ratio(base, R, t, Rd, y):
    out = []
    for row in y:
        est = estimate_derivatives(t, row, method="local_poly")
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append((est.dy / est.y) / vtc(R, Rd, base.focus_distance_mm))
    return np.array(out)


def blur_exponent(b, y):
    """-d log IQM / d log sigma at fixed R (central differences over the aperture axis; NaN at the ends)."""
    s = np.full(y.shape, np.nan)
    ly, lb = np.log(y), np.log(b)
    s[1:-1] = -(ly[2:] - ly[:-2]) / (lb[2:] - lb[:-2])
    return s


def binned(b, v):
    cells = []
    for lo, hi in zip(EDGES[:-1], EDGES[1:]):
        m = (b >= lo) & (b < hi) & np.isfinite(v)
        cells.append((float(np.median(v[m])), int(m.sum())) if m.any() else (np.nan, 0))
    return cells


def margin(cells):
    """Lower edge of the lowest bin from which every populated bin up to B_REF's top stays within TOL of 1."""
    m = None
    for lo, (med, n) in reversed(list(zip(EDGES[:-1], cells))):
        if n == 0 or lo >= B_REF[1]:
            continue
        if abs(med - 1) > TOL:
            break
        m = lo
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--textures", default="noise_b100,oriented_b100,grass")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--step-mm", type=float, default=10.0)
    ap.add_argument("--patches", type=int, default=2, help="texture patches (the tile rolled by k / patches of its size)")
    args = ap.parse_args()
    base = load_spec("paper").with_overrides({"camera.resolution_px": [args.resolution, args.resolution],
                                              "render.renderer": "reference", "trajectory.step_mm": args.step_mm,
                                              "trajectory.stop_mm": 250.0})
    t0 = time.time()
    head = " ".join(f"{lo:>5g}-{hi:<3g}" for lo, hi in zip(EDGES[:-1], EDGES[1:]))
    print(f"median per bin of b = sigma / max(Lc, Lr), normalised by its median over {B_REF[0]:g} <= b < {B_REF[1]:g} "
          f"(Lc = 5, Lr = 4; "
          f"{args.resolution} px, R0 = 200 mm, 900 -> 250 mm in {args.step_mm:g} mm, apertures "
          f"{APERTURES_MM[0]:g}-{APERTURES_MM[-1]:g} mm, {args.patches} patch(es))")
    print(f"{'texture':>14} {'view':>8} {'b=2-4':>6}  {head}  margin")
    margins = {}
    for name in args.textures.split(","):
        tex0 = load_texture(name)
        base_t = base.with_overrides({"target.textures": [name]})
        bs, rs, ss = [], [], []
        for k in range(args.patches):
            shift = (k * tex0.shape[0] // args.patches, k * tex0.shape[1] // args.patches)
            R, t, Rd, b, y = grid(base_t, np.roll(tex0, shift, axis=(0, 1)))
            bs.append(b)
            rs.append(path_ratio(base_t, R, t, Rd, y))
            ss.append(blur_exponent(b, y))
        b = np.concatenate(bs).ravel()
        for view, v in (("ratio", np.concatenate(rs).ravel()), ("exponent", np.concatenate(ss).ravel())):
            big = (b >= B_REF[0]) & (b < B_REF[1]) & np.isfinite(v)
            large = float(np.median(v[big]))
            cells = binned(b, v / large)
            margins[(name, view)] = margin(cells)
            row = " ".join(f"{med:>9.2f}" if n else f"{'-':>9}" for med, n in cells)
            print(f"{name:>14} {view:>8} {large:6.2f}  {row}  {margins[(name, view)]}", flush=True)
        print(f"{'':>14} {'frames':>8} {'':>6}  " + " ".join(f"{n:>9d}" for _, n in binned(b, np.ones_like(b))))
    print(f"margins (lowest b from which the median stays within {TOL:.0%} of its large-blur value): "
          + ", ".join(f"{k[0]} {k[1]}: {v}" for k, v in margins.items()))
    print(f"{time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
