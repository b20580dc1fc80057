"""The periodic bilinear texture look-up of the reference sequence renderer
(``scipy.ndimage.map_coordinates(..., order=1, mode="grid-wrap")`` with the half-texel shift)
against the hand-written implementation it replaced, and against its defining properties."""

import numpy as np
import pytest

from vtcsuite.render.sequence import _bilinear_periodic


def bilinear_periodic_legacy(tex, rows, cols):
    """The hand-written look-up used before (texel (i, j) centred at (i + 0.5, j + 0.5)), kept
    here verbatim as the reference."""
    n0, n1 = tex.shape
    r, c = rows - 0.5, cols - 0.5
    r0, c0 = np.floor(r).astype(np.int64), np.floor(c).astype(np.int64)
    fr, fc = r - r0, c - c0
    r0m, r1m = np.mod(r0, n0), np.mod(r0 + 1, n0)
    c0m, c1m = np.mod(c0, n1), np.mod(c0 + 1, n1)
    return ((1 - fr) * ((1 - fc) * tex[r0m, c0m] + fc * tex[r0m, c1m])
            + fr * ((1 - fc) * tex[r1m, c0m] + fc * tex[r1m, c1m]))


@pytest.mark.parametrize("shape", [(7, 5), (64, 64), (1, 9)])
def test_matches_the_legacy_lookup_on_random_coordinates(shape):
    """Random coordinates far below 0 and far beyond the size (several periods), 2-D arrays."""
    rng = np.random.default_rng(11)
    tex = rng.random(shape)
    n0, n1 = shape
    rows = rng.uniform(-5.3 * n0, 6.7 * n0, (40, 30))
    cols = rng.uniform(-5.3 * n1, 6.7 * n1, (40, 30))
    got = _bilinear_periodic(tex, rows, cols)
    assert got.shape == rows.shape
    np.testing.assert_allclose(got, bilinear_periodic_legacy(tex, rows, cols), rtol=0, atol=1e-12)


def test_texel_centres_edges_and_period():
    """At texel centres the texel itself; half way between the last and the first texel the mean of
    the two (wrap-around); a shift by a whole period changes nothing."""
    rng = np.random.default_rng(2)
    tex = rng.random((6, 4))
    i, j = np.meshgrid(np.arange(6), np.arange(4), indexing="ij")
    np.testing.assert_allclose(_bilinear_periodic(tex, i + 0.5, j + 0.5), tex, rtol=0, atol=1e-15)
    edge = _bilinear_periodic(tex, np.array([0.0, 6.0]), np.array([2.5, 2.5]))
    np.testing.assert_allclose(edge, 0.5 * (tex[5, 2] + tex[0, 2]), rtol=0, atol=1e-15)
    r, c = rng.uniform(0, 6, 50), rng.uniform(0, 4, 50)
    np.testing.assert_allclose(_bilinear_periodic(tex, r - 12.0, c + 8.0), _bilinear_periodic(tex, r, c),
                               rtol=0, atol=1e-12)
