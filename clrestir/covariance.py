"""The covariance instrument (docs/algorithm.md §4): render one frame sequence with S
independent seeds per setting and measure what the mutation pass is meant to change.

Takes a scene, base RenderSettings and a list of mutation counts; for each count
renders the same F-frame sequence with S seeds and reports, over the seeds of the
last frame: per-pixel luminance variance, the Pearson correlation between pixels as
a function of offset up to the spatial radius, MSE / relMSE / FLIP against the
reference estimator (raw, Gaussian-blurred and OIDN-denoised), and the fraction of
duplicated reservoir samples. With ``settings.integrator`` = ``pt`` it measures ReSTIR
PT against the path reference at the same ``max_depth`` / ``indirect_only``
(``clrestir.integrators.path``); its mutation counts are the path mutation pass's.
Writes EXR maps, CSVs, a Markdown table, PNG plots and an image grid (raw / denoised,
full frame / zoomed crop, per setting).
"""

from __future__ import annotations

import csv
import io
import math
import textwrap
import time
from pathlib import Path

import numpy as np

from . import metrics
from .errors import ClrestirError
from .atomic import save_figure, write_text
from .imageio import rgb_channels, write_exr
from .instruments import duplicate_fraction, path_shared_fraction, shared_fraction

NEAR_DISTANCE = 2.0  # "neighbour" offsets: 0 < |d| <= 2 px
BLUR_SIGMA_PX = 2.0  # Gaussian blur used for the blurred errors

COLUMNS = (
    "scene", "mutations", "seeds", "frames", "width", "height", "spatial_neighbors", "spatial_radius", "mis",
    "samples_per_pixel", "mean_variance", "corr_near", "corr_near_se", "corr_near_delta",
    "corr_near_delta_se", "corr_far", "mse", "mse_se", "relmse",
    "flip", "blur_mse", "blur_relmse", "denoise_mse", "denoise_relmse", "denoise_flip", "duplicate_fraction", "shared_fraction",
    "black_fraction", "blotch_fraction", "acceptance_rate", "reference_spp", "reference_mse_floor", "render_s",
)
#: Columns a pt run adds (a DI run's CSV is what it was).
PT_COLUMNS = ("integrator", "max_depth", "indirect_only")


def render_stack(renderer, settings, seeds: int, frames: int, seed_base: int = 0, on_render=None):
    """Render the ``frames``-frame sequence with seeds seed_base .. seed_base+seeds-1.

    Returns (stack (S, H, W, 3) float64 of the last frames, (S, 2) array of
    (duplicate_fraction, shared_fraction) of the last frames' final reservoirs
    (clrestir.instruments; for ReSTIR PT's path reservoirs, one per pixel, 0 and
    ``path_shared_fraction``), mean acceptance rate of the last frames or None, seconds)."""
    from . import layout

    images, dups, acc = [], [], []
    t0 = time.perf_counter()
    for k in range(seeds):
        renderer.set_settings(settings.replace(seed=seed_base + k, frames=frames))
        last = renderer.render(frames)
        if not np.all(np.isfinite(last.image)):
            raise ClrestirError(f"seed {seed_base + k}: the frame contains NaN or Inf")
        images.append(last.image.astype(np.float64))
        res = renderer.reservoirs()
        if res.dtype == layout.PATH_RESERVOIR.dtype:
            dups.append((0.0, path_shared_fraction(res)))
        else:
            dups.append((duplicate_fraction(res), shared_fraction(res)))
        if last.acceptance_rate is not None:
            acc.append(last.acceptance_rate)
        if on_render is not None:
            on_render()
    return np.stack(images), np.array(dups), (float(np.mean(acc)) if acc else None), time.perf_counter() - t0


def _write_text(path: Path, text: str) -> None:
    write_text(path, text)


def _write_csv(path: Path, rows: list[dict], columns) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r[k]) for k in columns})
    _write_text(path, buf.getvalue())


def _fmt(v):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(rows: list[dict], title: str) -> str:
    """Markdown table of the main columns of ``rows``."""
    cols = [("mutations", "k"), ("mean_variance", "mean var"), ("corr_near", "corr |d|≤2"),
            ("corr_near_se", "±"), ("corr_near_delta", "Δ vs first"), ("corr_near_delta_se", "± (paired)"),
            ("corr_far", "corr 2<|d|≤r"), ("mse", "MSE"), ("relmse", "relMSE"),
            ("flip", "FLIP"), ("blur_mse", "blur MSE"), ("denoise_mse", "OIDN MSE"), ("denoise_relmse", "OIDN relMSE"),
            ("denoise_flip", "OIDN FLIP"), ("duplicate_fraction", "dup. (pixel)"), ("shared_fraction", "shared"), ("black_fraction", "black px"),
            ("blotch_fraction", "in blotches"), ("acceptance_rate", "accept")]
    lines = [f"### {title}", "", "| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k, _ in cols) + " |")
    return "\n".join(lines) + "\n"


def plot_correlation(curves: dict, path: Path, title: str) -> None:
    """PNG: mean |correlation| vs offset distance, one curve per setting label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.4), dpi=110)
    for label, (d, c) in curves.items():
        sel = d > 0
        ax.plot(d[sel], c[sel], marker="o", ms=3, lw=1.2, label=label)
    ax.set_xlabel("pixel offset distance [px]")
    ax.set_ylabel("mean |correlation| (luminance)")
    ax.set_title(textwrap.fill(title, 64), fontsize=8)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, format="png")
    plt.close(fig)


GRID_TILE_PX = 256  # full-frame tiles of the image grid are upscaled (nearest) to about this width


def blotch_crop(err_lum, size: int) -> tuple[int, int, int]:
    """(x0, y0, size): the size x size window with the largest sum of ``err_lum`` (H, W),
    e.g. the blurred squared error of a denoised frame, where blotches are."""
    h, w = err_lum.shape
    size = max(1, min(size, h, w))
    c = np.nan_to_num(np.asarray(err_lum, np.float64)).cumsum(0).cumsum(1)
    c = np.pad(c, ((1, 0), (1, 0)))
    win = c[size:, size:] - c[:-size, size:] - c[size:, :-size] + c[:-size, :-size]
    y0, x0 = np.unravel_index(int(np.argmax(win)), win.shape)
    return int(x0), int(y0), size


def _label_mask(text: str, width: int, height: int) -> np.ndarray:
    """(height, width) bool mask of ``text`` in PIL's built-in bitmap font."""
    from PIL import Image, ImageDraw

    im = Image.new("L", (width, height), 0)
    ImageDraw.Draw(im).text((3, 2), text, fill=255)
    return np.asarray(im) > 127


def write_image_grid(path: Path, rows: list[tuple[str, np.ndarray, np.ndarray | None]], crop: tuple[int, int, int],
                     exposure: float, captions: list[list[str]] | None = None) -> None:
    """PNG grid, one row per (label, raw frame, denoised frame or None) (H, W, 3)
    linear RGB: full frame | zoomed crop (raw), then the same denoised. The crop
    window (x0, y0, size) is outlined in the full frames. ``captions`` (one list per
    row, one string per column) are printed under the tiles (e.g. their MSE and FLIP).
    Written with imageio.write_png (labels are drawn as white pixels into the linear canvas)."""
    from .imageio import write_png

    h, w = rows[0][1].shape[:2]
    scale = max(1, GRID_TILE_PX // w)
    x0, y0, size = crop
    zoom = max(1, round(w * scale / size))
    tw, th = max(w * scale, size * zoom), max(h * scale, size * zoom)
    gap, head = 4, 14
    denoised = any(r[2] is not None for r in rows)
    cols = 4 if denoised else 2
    foot = head if captions else 0
    canvas = np.zeros((head + len(rows) * (th + head + foot + gap), cols * (tw + gap), 3), np.float32)
    gain = np.float32(2.0**exposure)

    def put(img, c, top, what):
        if img is None:
            return
        x = c * (tw + gap)
        if what == "full":
            t = np.repeat(np.repeat(img, scale, 0), scale, 1) * gain
            # outline of the crop window (pure green is unmistakable in a grey box)
            bx0, by0, bx1, by1 = x0 * scale, y0 * scale, (x0 + size) * scale - 1, (y0 + size) * scale - 1
            t[by0:by1 + 1, [bx0, bx1]] = (0.0, 1.0, 0.0)
            t[[by0, by1], bx0:bx1 + 1] = (0.0, 1.0, 0.0)
        else:
            t = np.repeat(np.repeat(img[y0:y0 + size, x0:x0 + size], zoom, 0), zoom, 1) * gain
        canvas[top:top + t.shape[0], x:x + t.shape[1]] = t

    def label(text, x, top):
        m = _label_mask(text, min(tw, canvas.shape[1] - x), head)
        canvas[top:top + head, x:x + m.shape[1]][m] = 1.0

    names = ["raw", f"raw, crop {size}x{size} at ({x0},{y0})", "OIDN", "OIDN, crop"][:cols]
    for c, n in enumerate(names):
        label(n, c * (tw + gap), 0)
    for i, (text, raw, dn) in enumerate(rows):
        top = head + i * (th + head + foot + gap)
        label(text, 0, top)
        top += head
        put(raw, 0, top, "full")
        put(raw, 1, top, "crop")
        if denoised:
            put(dn, 2, top, "full")
            put(dn, 3, top, "crop")
        if captions:
            for c, cap in enumerate(captions[i][:cols]):
                label(cap, c * (tw + gap), top + th)
    write_png(path, canvas)


def run_covariance(scene, settings, seeds: int, frames: int, mutations: list[int], reference_spp: int, out_dir,
                   progress: bool = True, name: str | None = None, denoiser: bool = True,
                   reference_seed: int = 1_000_003, flip_seeds: int = 8, reference=None) -> list[dict]:
    """Measure per-pixel variance, pixel-pair correlation and errors over seeds.

    For each k in ``mutations``, renders ``frames`` frames with ``settings`` (only
    ``mutations``, ``seed`` and ``frames`` are changed) for seeds 0 .. seeds-1, and
    keeps the last frame of each. Estimands (luminance unless stated, image-plane
    measure, uniform over pixels):

    - ``mean_variance``: mean over pixels of the per-pixel sample variance over seeds
      (radiance^2); map ``variance.Y`` in ``maps_k{k}.exr``.
    - ``corr_near`` / ``corr_far``: mean over offsets with 0 < |d| <= 2 px, resp.
      2 < |d| <= spatial_radius, of the pixel-averaged Pearson correlation at that
      offset (``metrics.correlation_by_offset``); ``corr_near_se`` is its
      delete-one-seed jackknife standard error. Every setting uses the same seeds,
      so ``corr_near_delta`` (minus the first setting's value) has a joint
      (paired) jackknife standard error ``corr_near_delta_se``, usually much smaller.
      Map ``corr_dx1.Y``: per-pixel r with the right neighbour. All offsets in ``correlation_k{k}.csv``.
    - ``mse``, ``relmse``, ``flip``: mean over seeds of the error of one frame against
      the reference estimator's mean (``Renderer.reference``, ``reference_spp``
      samples, seed ``reference_seed``, camera of the last frame); ``mse_se`` is the
      standard error over seeds. A noisy reference adds its own variance to every
      MSE: ``reference_mse_floor`` = mean stderr^2 of the reference, the same for all
      settings.
      FLIP (about 0.4 s per image on a CPU) is averaged over the first ``flip_seeds``
      seeds only.
    - ``blur_*``: errors of gaussian_blur(frame, 2 px) against gaussian_blur(ref, 2 px).
    - ``black_fraction`` / ``blotch_fraction``: mean over seeds of the fraction of the
      reference's lit pixels that the frame shows black (< 2 % of the reference), and of
      those in black groups of >= 4 pixels (``metrics.black_pixel_report``).
    - ``denoise_*``: errors of OIDN(frame - E, albedo, normal) + E against the
      (undenoised) reference, where E is the emission seen directly at the primary
      hit (the ``emission`` AOV, exact in every frame); albedo and normal are the
      noise-free G-buffer AOVs.
    - ``duplicate_fraction`` / ``shared_fraction``: mean over seeds of
      ``clrestir.instruments.duplicate_fraction`` (a pixel's R samples that are
      copies of each other; 0 for R = 1) and ``shared_fraction`` (valid samples that
      are bit-identical copies of a sample held by another reservoir of the buffer)
      of the last frame's final reservoirs.

    ``reference`` = (mean, stderr) (H, W, 3) reuses a reference computed before (with
    ``reference_spp`` samples, for the last frame's camera) instead of rendering one.

    ``settings.integrator`` = ``pt``: ReSTIR PT, and "the reference estimator" above is
    the path reference (``PathReference``, NEE + BSDF sampling with MIS at every vertex)
    at ``settings.max_depth`` / ``indirect_only``; ``mutations`` are the steps of PT's
    path mutation pass (kernels/restir/pt/mutation.h), a knob PT does not read is the caller's to refuse
    (``clrestir.sweep.check_integrator_knobs``), and the rows add ``PT_COLUMNS``. With
    ``indirect_only`` the frames contain no directly seen emission, so none is added
    back undenoised.

    Returns one dict per setting with the keys in ``COLUMNS``; writes into ``out_dir``:
    ``covariance.csv``, ``summary.md``, ``correlation_k{k}.csv``, ``maps_k{k}.exr``,
    ``reference.exr``, ``correlation_vs_distance.png``, ``image_grid.png`` (seed 0 of
    every setting, raw and OIDN-denoised, full frame and a zoomed crop where the first
    setting's denoised error is largest; last row the reference).
    """
    from .pipeline import Renderer

    if seeds < 2:
        raise ClrestirError(f"seeds: need at least 2 independent seeds, got {seeds}")
    if frames < 1 or reference_spp < 1:
        raise ClrestirError("frames and reference-spp must be >= 1")
    if not mutations or any((not isinstance(k, int)) or k < 0 for k in mutations):
        raise ClrestirError(f"mutations: need a list of integers >= 0, got {mutations!r}")
    pt = settings.integrator == "pt"
    from .sweep import check_path_depth

    check_path_depth(settings)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = name or (getattr(scene, "source", None) and Path(str(scene.source)).stem) or "scene"
    base = settings.replace(mutations=0, frames=frames).validate()
    renderer = Renderer(scene, base)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=seeds * len(mutations), desc=f"covariance {name}", unit="render", disable=None)

    if reference is None:
        if pt:
            from .integrators.path import PathReference

            estimator = PathReference(scene, base, device=renderer.device, data=renderer.data)
        else:
            estimator = renderer
        ref, ref_se = estimator.reference(reference_spp, seed=reference_seed, frame=frames - 1)
    else:
        ref, ref_se = (np.asarray(a, np.float64) for a in reference)
        if ref.shape != (base.resolution[1], base.resolution[0], 3):
            raise ClrestirError(f"reference: shape {ref.shape} does not match the resolution {base.resolution}")
    aovs = renderer.aovs(frames - 1)
    albedo, normal = aovs["albedo"], aovs["normal"]
    from .sweep import seen_emission

    emitted = seen_emission(aovs["emission"].astype(np.float64), base.integrator, base.indirect_only)
    ref_floor = float(np.mean(ref_se**2))
    write_exr(out / "reference.exr", {**rgb_channels(ref.astype(np.float32)),
                                      **rgb_channels(ref_se.astype(np.float32), "stderr")})
    ref_blur = metrics.gaussian_blur(ref, BLUR_SIGMA_PX)
    radius = max(float(base.spatial_radius), NEAR_DISTANCE)
    emitted_cache = {}

    def emitted_of_seed(i):
        """The emission in seed i's last frame: with the box filter each seed's frame is
        traced through its own sub-pixel jitter (render_stack uses seeds 0 .. S-1)."""
        if base.pixel_filter == "centre":
            return emitted
        if i not in emitted_cache:
            renderer.set_settings(base.replace(seed=i))
            emitted_cache[i] = seen_emission(renderer.aovs(frames - 1)["emission"].astype(np.float64),
                                             base.integrator, base.indirect_only)
        return emitted_cache[i]
    rows, curves, first_loo, grid = [], {}, None, []
    try:
        for k in mutations:
            s = base.replace(mutations=k)
            stack, dups, acc, secs = render_stack(renderer, s, seeds, frames, on_render=bar.update if bar else None)
            var = metrics.pixel_variance(stack)
            corr = metrics.correlation_by_offset(stack, radius)
            near = [d for d in corr if 0 < math.hypot(*d) <= NEAR_DISTANCE]
            far = [d for d in corr if NEAR_DISTANCE < math.hypot(*d) <= radius]
            near_half = [d for d in near if d[1] > 0 or (d[1] == 0 and d[0] > 0)]
            near_mean, near_se, near_loo = metrics.mean_correlation_jackknife(stack, near_half, replicates=True)
            if first_loo is None:
                first_loo = near_loo  # same seeds for every setting: jackknife the difference jointly
            per = {"mse": [], "relmse": [], "flip": [], "blur_mse": [], "blur_relmse": [],
                   "denoise_mse": [], "denoise_relmse": [], "denoise_flip": [], "black_fraction": [],
                   "blotch_fraction": []}
            grid_dn = None
            for i, img in enumerate(stack):
                black = metrics.black_pixel_report(img, ref, ref_se)
                per["black_fraction"].append(black["black_fraction"])
                per["blotch_fraction"].append(black["blotch_fraction"])
                per["mse"].append(metrics.mse(img, ref))
                per["relmse"].append(metrics.relmse(img, ref))
                do_flip = len(per["mse"]) <= flip_seeds
                if do_flip:
                    per["flip"].append(metrics.flip(img, ref))
                b = metrics.gaussian_blur(img, BLUR_SIGMA_PX)
                per["blur_mse"].append(metrics.mse(b, ref_blur))
                per["blur_relmse"].append(metrics.relmse(b, ref_blur))
                if denoiser:
                    # the directly seen emission is exact (no noise): denoise only the
                    # reflected light, else OIDN smears bright emitters into their surroundings
                    dn = metrics.denoise_reflected(img, emitted_of_seed(i), albedo, normal)
                    if grid_dn is None:
                        grid_dn = dn  # seed 0, the image grid's frame
                    per["denoise_mse"].append(metrics.mse(dn, ref))
                    per["denoise_relmse"].append(metrics.relmse(dn, ref))
                    if do_flip:
                        per["denoise_flip"].append(metrics.flip(dn, ref))
            row = {
                "scene": name, "mutations": k, "seeds": seeds, "frames": frames,
                "width": s.resolution[0], "height": s.resolution[1], "spatial_neighbors": s.spatial_neighbors,
                "spatial_radius": s.spatial_radius, "mis": s.mis, "samples_per_pixel": s.samples_per_pixel,
                "mean_variance": float(np.nanmean(var)),
                "corr_near": near_mean,
                "corr_near_se": near_se,
                "corr_near_delta": near_mean - rows[0]["corr_near"] if rows else 0.0,
                "corr_near_delta_se": metrics.jackknife_se(near_loo - first_loo),
                "corr_far": float(np.nanmean([corr[d] for d in far])) if far else None,
                "mse_se": float(np.std(per["mse"], ddof=1) / math.sqrt(seeds)),
                "duplicate_fraction": float(np.mean(dups[:, 0])), "shared_fraction": float(np.mean(dups[:, 1])),
                "acceptance_rate": acc, "reference_spp": reference_spp, "reference_mse_floor": ref_floor,
                "render_s": secs,
            }
            if pt:
                row.update(integrator="pt", max_depth=s.max_depth, indirect_only=s.indirect_only)
            for key, vals in per.items():
                row[key] = float(np.mean(vals)) if vals else None
            rows.append(row)
            grid.append((k, stack[0], grid_dn))
            curves[f"k={k}"] = metrics.correlation_vs_distance(corr)

            lum = metrics.luminance(stack)
            dev = lum - lum.mean(0)
            with np.errstate(invalid="ignore", divide="ignore"):
                r1 = np.full(var.shape, np.nan)
                r1[:, :-1] = (dev[:, :, :-1] * dev[:, :, 1:]).sum(0) / np.sqrt(
                    (dev[:, :, :-1] ** 2).sum(0) * (dev[:, :, 1:] ** 2).sum(0))
            write_exr(out / f"maps_k{k}.exr", {"variance.Y": var, "corr_dx1.Y": r1,
                                                **rgb_channels(stack.mean(0), "mean")})
            _write_csv(out / f"correlation_k{k}.csv",
                       [{"dx": d[0], "dy": d[1], "distance": math.hypot(*d), "corr": v} for d, v in sorted(corr.items())],
                       ("dx", "dy", "distance", "corr"))
    finally:
        if bar is not None:
            bar.close()

    _write_csv(out / "covariance.csv", rows, COLUMNS + (PT_COLUMNS if pt else ()))
    s0 = rows[0]
    title = (f"{name}: {s0['width']}x{s0['height']}, {seeds} seeds, {frames} frames, "
             f"{s0['spatial_neighbors']} neighbours r={s0['spatial_radius']:g}, mis={s0['mis']}")
    if pt:
        title += f", ReSTIR PT max depth {base.max_depth}{' indirect only' if base.indirect_only else ''}"
    _write_text(out / "summary.md", summary_markdown(rows, title))
    plot_correlation(curves, out / "correlation_vs_distance.png", title)
    # Image grid (seed 0 of every setting: the same random numbers up to the
    # mutations). The crop is where the first setting's denoised frame is furthest
    # from the reference after a 2 px blur (the low-frequency error: blotches), in
    # relative terms e^2 / (r^2 + m^2), r the blurred reference, m the mean reflected
    # luminance (so a dim wall's blotch counts as much as a bright floor's).
    refl = metrics.luminance(np.maximum(ref - emitted, 0.0))
    first = grid[0][2] if grid[0][2] is not None else grid[0][1]
    err = metrics.luminance(metrics.gaussian_blur(first - ref, BLUR_SIGMA_PX)) ** 2
    err = err / (metrics.luminance(metrics.gaussian_blur(ref, BLUR_SIGMA_PX)) ** 2 + float(np.mean(refl)) ** 2 + 1e-30)
    crop = blotch_crop(err, max(16, min(ref.shape[:2]) // 4))
    # exposure: the reference's 99th percentile of reflected luminance maps to 0.7
    # (little clipping, so noise stays visible in the bright regions)
    p99 = float(np.percentile(refl[refl > 0], 99)) if np.any(refl > 0) else 1.0
    exposure = math.log2(0.7 / p99) if p99 > 0 else 0.0
    write_image_grid(out / "image_grid.png",
                     [(f"k={k}, seed 0", raw, dn) for k, raw, dn in grid] + [(f"reference, {reference_spp} spp", ref, ref)],
                     crop, exposure)
    return rows
