"""Image error metrics and seed-ensemble statistics for the covariance instrument.

Takes linear-RGB images (H, W, 3) or stacks of them over independent seeds
(S, H, W, 3); produces scalar errors (MSE, relMSE, FLIP), filtered images (Gaussian
blur, OIDN denoising) and per-pixel / per-offset statistics over the seed axis
(variance, Pearson correlation between pixel pairs). Everything here calls a library
(numpy, scipy.ndimage, flip-evaluator, pyoidn) rather than re-implementing it.

Luminance is Rec. 709 / sRGB-primaries Y = 0.2126 R + 0.7152 G + 0.0722 B of the
linear radiance; every "per pixel" statistic below is of that luminance.
"""

from __future__ import annotations

import numpy as np

from .errors import ClrestirError

LUMINANCE_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])


def luminance(img: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance of linear RGB in the last axis: (..., 3) -> (...), float64."""
    a = np.asarray(img, np.float64)
    if a.shape[-1] != 3:
        raise ClrestirError(f"luminance: expected RGB in the last axis, got shape {a.shape}")
    return a @ LUMINANCE_WEIGHTS


def _pair(img, ref, name):
    a, b = np.asarray(img, np.float64), np.asarray(ref, np.float64)
    if a.shape != b.shape:
        raise ClrestirError(f"{name}: image shape {a.shape} differs from reference shape {b.shape}")
    return a, b


# ----------------------------------------------------------------------------- errors
def mse(img, ref) -> float:
    """Mean squared error (1/N) Σ (img - ref)^2 over all pixels and channels.

    Estimates the per-channel squared error of ``img`` as an estimator of ``ref``,
    in (radiance units)^2, averaged uniformly over pixels (image-plane measure).
    Against a *noisy* reference it is biased up by the reference's own variance.
    """
    a, b = _pair(img, ref, "mse")
    return float(np.mean((a - b) ** 2))


def relmse_map(img, ref, eps: float = 1e-2) -> np.ndarray:
    """Per-pixel relative squared error, (H, W): ``relmse``'s terms averaged over the
    channels, so that a few pixels' share of it can be read (its mean equals ``relmse``
    up to rounding)."""
    a, b = _pair(img, ref, "relmse_map")
    return ((a - b) ** 2 / (b**2 + eps)).mean(-1)


def relmse(img, ref, eps: float = 1e-2) -> float:
    """Relative MSE: mean over pixels and channels of (img - ref)^2 / (ref^2 + eps).

    ``eps`` (in radiance^2) keeps black reference pixels from dominating; with the
    default 1e-2 a pixel of reference 0.1 is weighted half as much as a bright one
    per unit of relative error. Dimensionless.
    """
    a, b = _pair(img, ref, "relmse")
    return float(np.mean((a - b) ** 2 / (b**2 + eps)))


def flip(img, ref) -> float:
    """Mean HDR-FLIP error of ``img`` against ``ref`` (flip-evaluator, NVIDIA FLIP).

    Both images are linear RGB radiance; negative values are clamped to 0 (HDR-FLIP
    needs non-negative input) and non-finite values are an error. Exposure: HDR-FLIP
    tone-maps both images at a range of exposures and keeps the per-pixel maximum
    LDR-FLIP error; the start and stop exposures and their count are computed by
    flip-evaluator from the *reference* image's luminance distribution (its
    default), with its default ACES tone mapper and 67 pixels per degree. So the
    score does not depend on any exposure we pick, but it does depend on the
    reference. Returns the mean of the per-pixel error map, in [0, 1].
    """
    import flip_evaluator

    a, b = _pair(img, ref, "flip")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ClrestirError("flip: images contain NaN or Inf")
    a = np.ascontiguousarray(np.maximum(a, 0.0), np.float32)
    b = np.ascontiguousarray(np.maximum(b, 0.0), np.float32)
    if not np.any(b > 0):
        # no exposure range from an all-black reference: flip-evaluator would print
        # "Start exposure must be smaller than stop exposure!" and end the process
        return float("nan")
    _, mean_error, _ = flip_evaluator.evaluate(b, a, "HDR", applyMagma=False)
    return float(mean_error)


# ----------------------------------------------------------------------------- filters
def gaussian_blur(img, sigma_px: float) -> np.ndarray:
    """Gaussian blur of an (H, W) or (H, W, C) image with standard deviation
    ``sigma_px`` pixels in x and y (channels are not mixed); borders replicate the
    edge pixel (scipy.ndimage ``mode='nearest'``). Returns float64."""
    a = np.asarray(img, np.float64)
    if sigma_px < 0:
        raise ClrestirError(f"gaussian_blur: sigma_px must be >= 0, got {sigma_px}")
    from scipy import ndimage

    sigma = (sigma_px, sigma_px) + (0.0,) * (a.ndim - 2)
    return ndimage.gaussian_filter(a, sigma=sigma, mode="nearest")


def denoise(img, albedo=None, normal=None) -> np.ndarray:
    """Intel Open Image Denoise (pyoidn, "RT" filter, HDR mode, high quality).

    ``img`` is linear HDR RGB (H, W, 3): negative and non-finite values are set to 0
    first. ``albedo`` (clipped to [0, 1]) and ``normal`` (world space, clipped to
    [-1, 1]) are optional noise-free auxiliary images from the G-buffer, so they
    are passed with ``clean_aux=True`` (OIDN does not prefilter them); ``normal``
    requires ``albedo``. Returns float32 (H, W, 3).
    """
    try:
        import pyoidn
    except ImportError:
        raise ClrestirError("denoise: pyoidn is not installed (pip install pyoidn)") from None
    a = np.asarray(img, np.float32)
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ClrestirError(f"denoise: expected an (H, W, 3) image, got shape {a.shape}")
    color = np.ascontiguousarray(np.maximum(np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0), 0.0))
    if normal is not None and albedo is None:
        raise ClrestirError("denoise: a normal image needs an albedo image too (OIDN)")
    aux = {}
    if albedo is not None:
        aux["albedo"] = np.ascontiguousarray(np.clip(np.asarray(albedo, np.float32), 0.0, 1.0))
    if normal is not None:
        aux["normal"] = np.ascontiguousarray(np.clip(np.asarray(normal, np.float32), -1.0, 1.0))
    for k, v in aux.items():
        if v.shape != color.shape:
            raise ClrestirError(f"denoise: {k} shape {v.shape} differs from image shape {color.shape}")
    return np.asarray(pyoidn.denoise(color, hdr=True, clean_aux=bool(aux), quality="high", **aux))


def denoise_reflected(img, emitted, albedo=None, normal=None) -> np.ndarray:
    """OIDN on the reflected light only: denoise(img - emitted) + emitted.

    ``emitted`` is the radiance of emitters seen directly at the primary hit (the
    G-buffer's emission AOV): it is exact, and left in the input OIDN smears bright
    emitters into their surroundings.
    """
    e = np.asarray(emitted, np.float32)
    return denoise(np.maximum(np.asarray(img, np.float32) - e, 0.0), albedo, normal) + e


# ----------------------------------------------------------------------------- seed ensembles
def _stack_luminance(stack) -> np.ndarray:
    a = np.asarray(stack)
    if a.ndim == 4 and a.shape[-1] == 3:
        a = luminance(a)
    elif a.ndim != 3:
        raise ClrestirError(f"expected a stack (S, H, W, 3) or (S, H, W), got shape {a.shape}")
    if a.shape[0] < 2:
        raise ClrestirError(f"need at least 2 seeds in the stack, got {a.shape[0]}")
    return np.asarray(a, np.float64)


def pixel_variance(stack) -> np.ndarray:
    """Per-pixel variance over seeds of the luminance: (S, H, W, 3) -> (H, W).

    Unbiased sample variance (ddof=1) of the S independent per-seed estimates of
    each pixel: estimates Var[L(p)] of one frame's pixel estimate, radiance^2.
    A (S, H, W) stack is taken as luminance already.
    """
    return _stack_luminance(stack).var(axis=0, ddof=1)


def _half_offsets(radius: float):
    """Offsets (dx, dy) with dx^2 + dy^2 <= radius^2 and (dy > 0 or dy == 0 and dx >= 0):
    one of each pair ±d (the correlation at -d equals that at d: same pixel pairs)."""
    r = int(np.floor(radius))
    out = []
    for dy in range(0, r + 1):
        for dx in range(-r, r + 1):
            if dx * dx + dy * dy <= radius * radius + 1e-9 and (dy > 0 or dx >= 0):
                out.append((dx, dy))
    return out


def _overlap(h, w, dx, dy):
    """Slices (p, q) selecting every pixel p with q = p + (dx, dy) inside the image."""
    ys, yq = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
    xs, xq = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
    return (ys, xs), (yq, xq)


def _valid(norm, vals):
    """Pixels whose deviation norm over seeds is non-zero relative to their magnitude
    (float noise on a constant pixel, e.g. an emitter seen directly, is not variance)."""
    scale = np.maximum(np.abs(vals).max(axis=0), 1e-300)
    return norm > 1e-9 * scale


def _unit_deviations(lum):
    """Per-pixel deviations from the seed mean, scaled to unit Euclidean norm over
    seeds, so that Pearson r(p, q) = Σ_s z_p[s] z_q[s]. Zero-variance pixels -> NaN."""
    dev = lum - lum.mean(axis=0)
    norm = np.sqrt((dev**2).sum(axis=0))
    ok = _valid(norm, lum)
    z = np.full_like(dev, np.nan)
    z[:, ok] = dev[:, ok] / norm[ok]
    return z


def correlation_by_offset(stack, radius: float) -> dict:
    """Mean Pearson correlation between pixel pairs at each offset (dx, dy).

    For every offset with dx^2 + dy^2 <= radius^2 and every pixel p with p + (dx, dy)
    inside the image, r(p, p+d) is the sample Pearson correlation over the S seeds of
    the two pixels' luminance estimates; the returned value is the mean of r over
    all such pixels where both pixels have non-zero variance (uniform over pixels,
    image-plane measure). It estimates the average correlation coefficient of the
    renderer's error at that offset. Independent pixels give 0 in expectation (the
    sample r is unbiased at rho = 0; for rho != 0 it is biased towards 0 by about
    rho (1 - rho^2) / (2 S)). (0, 0) gives exactly 1; d and -d give the same value.

    Parameters
    ----------
    stack : (S, H, W, 3) linear RGB over S independent seeds, or (S, H, W) luminance.
    radius : largest offset length, pixels.

    Returns
    -------
    dict mapping (dx, dy) -> float (NaN where no valid pixel pair exists).
    """
    lum = _stack_luminance(stack)
    z = _unit_deviations(lum)
    _, h, w = z.shape
    out = {}
    for dx, dy in _half_offsets(radius):
        if abs(dx) >= w or abs(dy) >= h:
            val = float("nan")
        else:
            p, q = _overlap(h, w, dx, dy)
            r = np.einsum("sij,sij->ij", z[(slice(None),) + p], z[(slice(None),) + q])
            val = float(np.nanmean(r)) if np.isfinite(r).any() else float("nan")
        out[(dx, dy)] = val
        out[(-dx, -dy)] = val
    return out


def _jackknife_pairs(lum, offsets):
    """Full-sample and delete-one-seed mean correlations: (full (D,), loo (D, S))."""
    s_count, h, w = lum.shape

    def mean_r(a, b):
        da, db = a - a.mean(0), b - b.mean(0)
        na, nb = np.sqrt((da**2).sum(0)), np.sqrt((db**2).sum(0))
        ok = _valid(na, a) & _valid(nb, b)
        return float(np.mean((da * db).sum(0)[ok] / (na[ok] * nb[ok]))) if ok.any() else np.nan

    full, loo = [], []
    for dx, dy in offsets:
        p, q = _overlap(h, w, dx, dy)
        a = lum[(slice(None),) + p].reshape(s_count, -1)
        b = lum[(slice(None),) + q].reshape(s_count, -1)
        full.append(mean_r(a, b))
        loo.append([mean_r(np.delete(a, k, 0), np.delete(b, k, 0)) for k in range(s_count)])
    return np.array(full), np.array(loo)


def _jackknife_se(loo):
    n = loo.shape[-1]
    return np.sqrt((n - 1) / n * np.sum((loo - loo.mean(-1, keepdims=True)) ** 2, axis=-1))


def correlation_jackknife(stack, offsets) -> dict:
    """Delete-one-seed jackknife of ``correlation_by_offset`` at the given offsets.

    Seeds are independent and identically distributed, so removing one seed at a
    time and recomputing the mean correlation (whole images at once) gives a standard
    error that accounts for the spatial dependence between pixel pairs, which a
    standard error over pixels would not. Returns {(dx, dy): (mean_r, stderr)}; the
    mean is the full-sample value, equal to ``correlation_by_offset``'s.
    """
    offsets = list(offsets)
    full, loo = _jackknife_pairs(_stack_luminance(stack), offsets)
    se = _jackknife_se(loo)
    return {d: (float(full[i]), float(se[i])) for i, d in enumerate(offsets)}


def mean_correlation_jackknife(stack, offsets, replicates: bool = False):
    """Mean over ``offsets`` of the pixel-averaged correlation, with its delete-one-
    seed jackknife standard error (the offsets' estimates are dependent; the
    jackknife of their average accounts for that). Returns (mean, stderr), and with
    ``replicates=True`` also the (S,) leave-one-seed-out means, so that a difference
    between two stacks rendered with the same seeds can be jackknifed jointly
    (``jackknife_se(loo_a - loo_b)``)."""
    full, loo = _jackknife_pairs(_stack_luminance(stack), list(offsets))
    out = (float(np.mean(full)), float(_jackknife_se(loo.mean(axis=0))))
    return out + (loo.mean(axis=0),) if replicates else out


def jackknife_se(replicates) -> float:
    """Jackknife standard error sqrt((n-1)/n Σ (θ_(i) - mean θ_(.))^2) from the n
    leave-one-out replicates θ_(i)."""
    return float(_jackknife_se(np.asarray(replicates, np.float64)))


def correlation_vs_distance(corr: dict):
    """Radial profile of ``correlation_by_offset``: (distances, mean |corr|).

    Offsets are binned by Euclidean length rounded to the nearest integer pixel;
    each bin's value is the mean over its offsets of |mean correlation at that
    offset| (the absolute value is taken *after* averaging over pixels, so that
    sampling noise of the per-pixel r does not add a positive floor). NaN offsets
    are skipped. Returns two float arrays sorted by distance (distance 0 -> 1).
    """
    bins: dict[int, list] = {}
    for (dx, dy), v in corr.items():
        if np.isfinite(v):
            bins.setdefault(int(round(np.hypot(dx, dy))), []).append(abs(v))
    d = np.array(sorted(bins), np.float64)
    return d, np.array([np.mean(bins[int(k)]) for k in d], np.float64)


# ----------------------------------------------------------------------- black pixels
#: A pixel is "black" when its luminance is below this fraction of the reference's.
BLACK_FRACTION = 0.02
#: ... and "lit in the reference" when the reference's luminance exceeds this many of
#: its own standard errors (so reference noise around 0 is never called lit).
LIT_Z = 4.0
#: Black pixels in 8-connected groups of at least this many are a blotch.
BLOTCH_MIN_PIXELS = 4


def lit_pixels(ref, ref_stderr=None, lit_z: float = LIT_Z) -> np.ndarray:
    """(H, W) bool: pixels the reference lights, luminance > 0 and, with ``ref_stderr``,
    > ``lit_z`` times the luminance of the per-channel standard errors (an upper bound
    on the standard error of the luminance, so the test is conservative)."""
    y = luminance(ref)
    lit = y > 0
    if ref_stderr is not None:
        lit &= y > lit_z * luminance(np.abs(_pair(ref_stderr, ref, "lit_pixels")[0]))
    return lit


def black_pixels(img, ref, ref_stderr=None, frac: float = BLACK_FRACTION, lit_z: float = LIT_Z) -> np.ndarray:
    """(H, W) bool: pixels lit in the reference (``lit_pixels``) whose luminance in
    ``img`` is below ``frac`` times the reference's: the "black holes" a reused,
    occluded or over-copied sample leaves in a ReSTIR frame."""
    a, b = _pair(img, ref, "black_pixels")
    return lit_pixels(b, ref_stderr, lit_z) & (luminance(a) < frac * luminance(b))


def black_pixel_fraction(img, ref, ref_stderr=None, frac: float = BLACK_FRACTION, lit_z: float = LIT_Z) -> float:
    """Fraction of the reference's lit pixels that ``img`` shows black (``black_pixels``);
    0 when nothing is lit. Dimensionless, uniform over the lit pixels."""
    lit = lit_pixels(_pair(img, ref, "black_pixel_fraction")[1], ref_stderr, lit_z)
    n = int(lit.sum())
    return float(black_pixels(img, ref, ref_stderr, frac, lit_z).sum() / n) if n else 0.0


def blotches(mask, min_pixels: int = BLOTCH_MIN_PIXELS) -> dict:
    """Connected groups (8-connectivity, scipy.ndimage.label) of a boolean (H, W) mask.

    Returns ``count`` (groups of >= ``min_pixels``), ``pixels`` (pixels in those
    groups), ``largest`` (pixels in the largest group of any size) and ``isolated``
    (pixels in groups smaller than ``min_pixels``). Independent black pixels are
    speckle that a denoiser removes; groups are blotches it cannot."""
    from scipy import ndimage

    m = np.asarray(mask, bool)
    if m.ndim != 2:
        raise ClrestirError(f"blotches: expected an (H, W) mask, got shape {m.shape}")
    labels, n = ndimage.label(m, structure=np.ones((3, 3), bool))
    sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    big = sizes >= min_pixels
    return {"count": int(big.sum()), "pixels": int(sizes[big].sum()),
            "largest": int(sizes.max()) if n else 0, "isolated": int(sizes[~big].sum())}


def black_pixel_report(img, ref, ref_stderr=None) -> dict:
    """``black_fraction`` (``black_pixel_fraction``) and ``blotch_fraction`` (lit pixels
    that lie in black groups of >= ``BLOTCH_MIN_PIXELS``, ``blotches``) of one image,
    plus ``largest_blotch`` in pixels."""
    a, b = _pair(img, ref, "black_pixel_report")
    lit = lit_pixels(b, ref_stderr)
    n = int(lit.sum())
    bl = blotches(black_pixels(a, b, ref_stderr))
    return {"black_fraction": black_pixel_fraction(a, b, ref_stderr),
            "blotch_fraction": bl["pixels"] / n if n else 0.0, "largest_blotch": bl["largest"]}
