"""Black-pixel and blotch measures (clrestir.metrics): pixels the reference lights but
a frame shows black, and how they cluster. Exact counts on constructed images, so each
assertion fails for an off-by-one threshold, a wrong denominator or a wrong
connectivity."""

import numpy as np
import pytest

from clrestir import metrics


def _images(h=32, w=32):
    ref = np.zeros((h, w, 3))
    ref[:, : w // 2] = 1.0  # the left half is lit, the right half black in the reference too
    return ref, ref.copy()


def test_black_fraction_counts_lit_pixels_only():
    ref, img = _images()
    img[0, 0] = 0.0  # isolated black pixel, lit in the reference
    img[10:13, 3:6] = 0.0  # a 3x3 blotch
    img[5, 20] = 0.0  # already black in the reference: not counted
    lit = 32 * 16
    assert metrics.black_pixel_fraction(img, ref) == pytest.approx(10 / lit)
    rep = metrics.black_pixel_report(img, ref)
    assert rep["black_fraction"] == pytest.approx(10 / lit)
    assert rep["blotch_fraction"] == pytest.approx(9 / lit)
    assert rep["largest_blotch"] == 9


def test_black_threshold_is_relative_to_the_reference():
    ref, img = _images()
    img[:, :16] = ref[:, :16] * (metrics.BLACK_FRACTION * 1.01)  # just above 2 %: not black
    assert metrics.black_pixel_fraction(img, ref) == 0.0
    img[:, :16] = ref[:, :16] * (metrics.BLACK_FRACTION * 0.99)  # just below: every lit pixel black
    assert metrics.black_pixel_fraction(img, ref) == 1.0
    # negative control: a uniformly dark but not black frame has no black pixels
    assert metrics.black_pixel_fraction(0.5 * ref, ref) == 0.0


def test_lit_needs_the_reference_above_its_noise():
    ref, img = _images()
    stderr = np.zeros_like(ref)
    stderr[:, :8] = 1.0 / metrics.LIT_Z * 1.5  # left quarter: reference within 4 stderr of 0
    img[:] = 0.0
    assert metrics.black_pixel_fraction(img, ref) == 1.0
    assert metrics.black_pixel_fraction(img, ref, stderr) == 1.0  # of the 8 lit columns, all black
    assert metrics.lit_pixels(ref, stderr).sum() == 32 * 8
    assert metrics.lit_pixels(ref).sum() == 32 * 16


def test_blotches_use_eight_connectivity_and_the_size_threshold():
    m = np.zeros((10, 10), bool)
    m[0, 0] = m[1, 1] = m[2, 2] = m[3, 3] = True  # a diagonal: one 8-connected group of 4
    m[8, 8] = m[8, 9] = True  # a pair: isolated
    m[5, 0] = True
    b = metrics.blotches(m)
    assert b == {"count": 1, "pixels": 4, "largest": 4, "isolated": 3}
    assert metrics.blotches(m, min_pixels=5)["count"] == 0
    assert metrics.blotches(np.zeros((4, 4), bool)) == {"count": 0, "pixels": 0, "largest": 0, "isolated": 0}
    with pytest.raises(Exception, match="mask"):
        metrics.blotches(np.zeros((4, 4, 3), bool))
