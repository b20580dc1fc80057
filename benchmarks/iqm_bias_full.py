"""IQM bias of the --full profile on single frames: Mitsuba (2 x 512 spp, debiased by the two
half-budget images) against the noise-free reference, paper camera (256 px, a = 8 mm).

Run: .venv/bin/python benchmarks/iqm_bias_full.py [--textures noise_b100,noise_b075,grass]
"""

import argparse

from vtcsuite.analysis import iqm
from vtcsuite.render.mitsuba_renderer import render_mitsuba_seeds
from vtcsuite.render.reference import render_reference
from vtcsuite.scenes.textures import load_texture
from vtcsuite.scenes.spec import load_spec


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--textures", default="noise_b100,noise_b075,grass")
    ap.add_argument("--half-spp", type=int, default=512)
    args = ap.parse_args()
    s = load_spec("paper")
    w = s.data["iqm"]["window_fraction"]
    for name in args.textures.split(","):
        tex = load_texture(name)
        for R in (300.0, 600.0, 900.0):
            ref = iqm(render_reference(s, tex, R), window=w)
            (a, b), info = render_mitsuba_seeds(s, tex, R, seeds=[1, 101], spp=args.half_spp)
            m = iqm(0.5 * (a + b), window=w)
            deb = 2 * m - 0.5 * (iqm(a, window=w) + iqm(b, window=w))
            print(f"{name:>12} R = {R:.0f} mm, {2 * info['spp']} spp: raw bias {100 * (m / ref - 1):+.2f} %, "
                  f"debiased {100 * (deb / ref - 1):+.2f} %", flush=True)


if __name__ == "__main__":
    main()
