"""Speed-versus-accuracy sweeps: render a grid of knob configurations, time them,
and score each frame against a cached high-spp reference.

Takes a scene (path, shipped name or ``Scene``) and a grid ``{knob: [values]}``, with
either integrator (``integrator`` = ``di``: ReSTIR DI, scored against the direct-light
reference estimator; ``pt``: ReSTIR PT, scored against the path reference at the same
``max_depth`` and ``indirect_only``, ``clrestir.integrators.path``);
produces one row per configuration (median ms per frame and per stage, MSE, relMSE,
FLIP, relMSE after OIDN, neighbour correlation, efficiency 1/(relMSE x ms), Pareto
flag, equal-time error ratio against independent sampling) and an output folder
(CSV, Markdown, PNG plots, each configuration's image). Tasks are (configuration,
seed) pairs that run serially here or as Dask tasks (``clrestir.distributed``).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import os
import time
from pathlib import Path

import numpy as np

from .errors import ClrestirError
from .settings import KNOBS, RenderSettings

STAGES = ("gbuffer", "initial", "temporal", "mutation", "spatial", "shade")
# Knobs a grid may not vary: they are arguments of the sweep itself.
NOT_IN_GRID = {
    "resolution": "use resolution (--resolution)",
    "frames": "use frames (--frames)",
    "seed": "use seeds (--seeds)",
    "device": "not a render knob",
    "pixel_filter": "the reference depends on it: use --pixel-filter",
    "integrator": "the reference depends on it: use --integrator",
    "max_depth": "the reference depends on it: use --max-depth",
    "indirect_only": "the reference depends on it: use --indirect-only",
}
#: The knobs ReSTIR PT reads (clrestir/integrators/pt.py ``_pt_values`` and the host's
#: G-buffer pass); every other knob is ReSTIR DI's alone (candidate counts, visibility
#: reuse, spatial rounds, the triangle hop, the adaptive step, mutation visibility), and a
#: sweep or covariance run of pt that names one is refused rather than silently ignoring
#: it. Of mutation_placement's values PT runs integrators/pt_mutation.PT_PLACEMENTS and
#: refuses the others (pt_mutation.check, also for a --grid value here).
#: tests/pt/test_pt_sweep.py checks that each knob outside this set leaves a PT frame
#: bit-identical.
PT_KNOBS = frozenset({"integrator", "resolution", "frames", "seed", "temporal", "temporal_cap", "spatial_neighbors",
                      "spatial_radius", "mis", "normal_threshold", "depth_threshold", "pixel_filter", "pixel_jitter",
                      "max_depth",
                      "indirect_only", "device", "mutations", "mutation_step", "mutation_kernel",
                      "mutation_independent_prob", "mutation_placement"})
#: The knobs only path integrators read (DI ignores them).
PATH_ONLY_KNOBS = ("max_depth", "indirect_only")
PT_MIS = ("pairwise", "constant")  # integrators/pt.py refuses the others
DEFAULT_RESOLUTION = (128, 128)
DEFAULT_FRAMES = 8
REFERENCE_SEED = 0x5EED  # the high-spp reference; equal-time runs use other seeds
INDEPENDENT_SEED = 1 << 20  # + sweep seed: equal-time independent-sampling estimates


# --------------------------------------------------------------------------- grid
def _parse_value(name: str, text, default):
    """One grid value, typed like the knob's default."""
    if not isinstance(text, str):
        return text
    t = text.strip()
    if isinstance(default, bool):
        low = t.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ClrestirError(f"--grid {name}={text}: expected true/false")
    if isinstance(default, int):
        try:
            return int(t)
        except ValueError:
            raise ClrestirError(f"--grid {name}={text}: expected an integer") from None
    if isinstance(default, float):
        try:
            return float(t)
        except ValueError:
            raise ClrestirError(f"--grid {name}={text}: expected a number") from None
    return t


def parse_grid(items) -> dict[str, list]:
    """``["mis=constant,pairwise", "mutations=0,1"]`` -> ``{"mis": [...], ...}`` (typed).

    Raises ClrestirError (one line) for a malformed item, an unknown knob or a value
    of the wrong type. Values are checked against the knob's range by ``validate_grid``.
    """
    grid: dict[str, list] = {}
    defaults = RenderSettings()
    for item in items:
        if "=" not in item:
            raise ClrestirError(f"--grid {item}: expected KNOB=V1,V2,...")
        key, vals = item.split("=", 1)
        name = key.strip().replace("-", "_")
        _check_name(name, key)
        if name in grid:
            raise ClrestirError(f"--grid {key}: given twice")
        values = [v for v in vals.split(",") if v.strip()]
        if not values:
            raise ClrestirError(f"--grid {key}: no values")
        grid[name] = [_parse_value(key, v, getattr(defaults, name)) for v in values]
    return grid


def _check_name(name: str, shown: str | None = None):
    shown = shown or name
    if name in NOT_IN_GRID:
        raise ClrestirError(f"--grid {shown}: cannot be swept ({NOT_IN_GRID[name]})")
    if name not in KNOBS:
        raise ClrestirError(f"--grid {shown}: unknown knob; choose from {', '.join(k for k in KNOBS if k not in NOT_IN_GRID)}")


def check_integrator_knobs(integrator: str, names, where: str = "--grid ", settings=None) -> None:
    """Raise ClrestirError (one line) for the first knob of ``names`` that ``integrator``
    does not read: a DI-only knob with ``pt`` (``PT_KNOBS``), ``max_depth`` or
    ``indirect_only`` with ``di``; with ``settings`` (the values of ``names``), also a
    ``mutation_placement`` that ``pt`` does not run (pt_mutation.PT_PLACEMENTS)."""
    for name in names:
        opt = where + name.replace("_", "-")
        if integrator == "pt" and name not in PT_KNOBS:
            raise ClrestirError(f"{opt}: does not apply to --integrator pt (a ReSTIR DI knob)")
        if integrator == "pt" and name == "mutation_placement" and settings is not None:
            from .integrators.pt_mutation import PT_PLACEMENTS

            if settings.mutation_placement not in PT_PLACEMENTS:
                raise ClrestirError(f"{opt} {settings.mutation_placement}: not supported with --integrator pt "
                                    f"({', '.join(PT_PLACEMENTS)} are)")
        if integrator == "di" and name in PATH_ONLY_KNOBS:
            raise ClrestirError(f"{opt}: only with --integrator pt (ReSTIR DI renders direct light)")


def check_path_depth(settings) -> None:
    """Raise ClrestirError (one line) for pt with ``indirect_only`` and ``max_depth`` < 3:
    indirect light needs paths of 3 segments or more, so that image is black by
    definition (nothing to measure, and no error scale for relMSE or FLIP)."""
    if settings.integrator == "pt" and settings.indirect_only and settings.max_depth < 3:
        raise ClrestirError(f"--indirect-only with --max-depth {settings.max_depth}: indirect light needs paths of "
                            "3 or more segments (--max-depth >= 3); the image would be black")


def validate_grid(grid: dict, base: RenderSettings) -> list[dict]:
    """Every configuration of ``grid`` (cartesian product, in the grid's order) as a
    dict of knob values, each validated; raises ClrestirError before any work (also for
    a knob the base's integrator does not read, ``check_integrator_knobs``)."""
    if not isinstance(grid, dict):
        raise ClrestirError("grid: expected a mapping {knob: [values]}")
    defaults = RenderSettings()
    clean = {}
    for name, values in grid.items():
        _check_name(name)
        if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
            values = [values]
        values = [_parse_value(name, v, getattr(defaults, name)) for v in values]
        if not values:
            raise ClrestirError(f"--grid {name}: no values")
        for v in values:
            try:
                base.replace(**{name: v}).validate()
            except ClrestirError as err:
                raise ClrestirError(f"--grid {name}={v}: {err}") from None
        clean[name] = values
    check_integrator_knobs(base.integrator, clean)
    check_path_depth(base)
    if base.integrator == "pt":
        bad = [v for v in clean.get("mis", [base.mis]) if v not in PT_MIS]
        if bad:
            raise ClrestirError(f"mis={bad[0]}: the pt integrator supports {' and '.join(PT_MIS)} (constant is biased)")
        from .integrators.pt_mutation import PT_PLACEMENTS

        if any(v > 0 for v in clean.get("mutations", [base.mutations])):
            bad = [v for v in clean.get("mutation_placement", [base.mutation_placement]) if v not in PT_PLACEMENTS]
            if bad:
                raise ClrestirError(f"mutation-placement={bad[0]}: not supported for pt "
                                    f"({', '.join(PT_PLACEMENTS)} are)")
    if base.integrator == "di" and any(v > 0 for v in clean.get("mutations", [base.mutations])):
        from . import program
        from .passes import MUTATE

        if not (program.KERNEL_DIR / MUTATE.file).is_file():
            raise ClrestirError("--grid mutations: values > 0 need the mutation kernel (kernels/passes/di/mutate.cl), "
                                "which is not in this build")
    configs = [dict(zip(clean, combo)) for combo in itertools.product(*clean.values())]
    for c in configs:  # combinations can violate joint constraints (e.g. candidate sums)
        try:
            base.replace(**c).validate()
        except ClrestirError as err:
            raise ClrestirError(f"--grid configuration {c}: {err}") from None
    return configs


# --------------------------------------------------------------------------- Pareto
def pareto_mask(rows, x: str = "ms_per_frame", y: str = "relmse") -> list[bool]:
    """True for rows that no other row dominates (x <= and y <=, one strictly);
    lower is better on both axes. Rows with a non-finite value are never optimal."""
    pts = [(float(r[x]), float(r[y])) for r in rows]
    out = []
    for i, (xi, yi) in enumerate(pts):
        if not (np.isfinite(xi) and np.isfinite(yi)):
            out.append(False)
            continue
        dominated = any(
            j != i and np.isfinite(xj) and np.isfinite(yj) and xj <= xi and yj <= yi and (xj < xi or yj < yi)
            for j, (xj, yj) in enumerate(pts)
        )
        out.append(not dominated)
    return out


# --------------------------------------------------------------------------- scenes and hashing
def load_sweep_scene(scene):
    """A ``Scene`` from a Scene, a path or a shipped scene name."""
    from .scene import load_scene
    from .scene.model import Scene

    if isinstance(scene, Scene):
        return scene
    path = Path(scene)
    if not path.exists():
        from .scene.catalog import shipped_scenes

        match = [s.path for s in shipped_scenes() if s.name == str(scene)]
        if not match:
            raise ClrestirError(f"{scene}: no such file, and no shipped scene of that name")
        path = Path(match[0])
    return load_scene(path)


def scene_hash(scene) -> str:
    """Content hash of a Scene: geometry, materials, lights, cameras of every frame used."""
    h = hashlib.sha256()
    for a in (scene.positions, scene.indices, scene.material_ids, scene.normals, scene.uvs):
        if a is not None:
            a = np.ascontiguousarray(a)
            h.update(str((a.dtype, a.shape)).encode())
            h.update(a.tobytes())
    h.update(repr([dataclasses.astuple(m) for m in scene.materials]).encode())
    h.update(repr([dataclasses.astuple(pl) for pl in scene.lights]).encode())
    for t in scene.textures:
        h.update(np.ascontiguousarray(t, np.float32).tobytes())
    return h.hexdigest()


def _reference_kernel_hash(integrator: str = "di") -> str:
    """Hash of the device code the reference estimator of ``integrator`` depends on (not
    the ReSTIR passes): for ``pt`` the path reference's kernel too."""
    from . import layout, passes, program

    root = program.KERNEL_DIR
    # whole folders, so a header that moves or is added still counts (restir/ holds the
    # target functions the reference shares with ReSTIR; a change there may move both)
    files = sorted(p for d in ("common", "scene", "restir") for p in (root / d).rglob("*") if p.is_file())
    files += [root / "passes" / "reference.cl", root / "passes" / "gbuffer.cl"]
    if integrator == "pt":
        files.append(root / passes.PATH_REFERENCE.file)
    h = hashlib.sha256(Path(layout.__file__).read_bytes())
    for p in files:
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())  # a named file that is gone is an error, not a silent skip
    return h.hexdigest()


def reference_key(scene, resolution, frame: int, spp: int, seed: int = REFERENCE_SEED,
                  pixel_filter: str = "box", integrator: str = "di", max_depth: int | None = None,
                  indirect_only: bool = False) -> str:
    """Cache key of a reference: scene content, camera of ``frame``, resolution, spp,
    seed, pixel filter and the reference estimator's device code; for ``integrator``
    ``pt`` (the path reference) also the integrator, ``max_depth`` and ``indirect_only``,
    which change what is estimated (a DI key is what it was before pt existed, so DI
    cache entries stay valid)."""
    cam = scene.camera_at(frame)
    fields = {"scene": scene_hash(scene), "camera": dataclasses.astuple(cam), "resolution": list(resolution),
              "spp": spp, "seed": seed, "kernels": _reference_kernel_hash(integrator),
              "format": 3,  # 2: + emission AOV; 3: + pixel checksum
              "pixel_filter": pixel_filter}
    if integrator == "pt":
        if max_depth is None:
            raise ClrestirError("reference_key: the pt reference needs max_depth")
        fields.update(integrator="path", max_depth=int(max_depth), indirect_only=bool(indirect_only))
    elif integrator != "di":
        raise ClrestirError(f"reference_key: unknown integrator {integrator!r}")
    doc = json.dumps(fields, sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:24]


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "clrestir" / "references"


# --------------------------------------------------------------------------- per-process renderers
_RENDERERS: dict = {}  # (scene key, resolution, device, filter, integrator) -> (Renderer, info); one per process


def path_knobs(settings) -> tuple:
    """(integrator, max_depth, indirect_only) of a RenderSettings or a knob dict: what,
    besides the scene, camera and pixel filter, decides which reference a sweep needs
    (max_depth and indirect_only only matter for pt)."""
    get = settings.get if isinstance(settings, dict) else (lambda k, d=None: getattr(settings, k, d))
    integrator = get("integrator", "di")
    if integrator == "pt":
        return "pt", int(get("max_depth", RenderSettings().max_depth)), bool(get("indirect_only", False))
    return "di", None, False


def seen_emission(emission, integrator: str = "di", indirect_only: bool = False):
    """The directly seen emission a frame contains (the ``emission`` AOV), which the
    denoised score adds back undenoised: none when pt leaves out paths of 1 segment."""
    return np.zeros_like(emission) if integrator == "pt" and indirect_only else emission


def _scene_key(scene_arg) -> str:
    from .scene.model import Scene

    return scene_hash(scene_arg) if isinstance(scene_arg, Scene) else str(scene_arg)


def get_renderer(scene_arg, resolution, device_spec=None, pixel_filter: str = "box", integrator: str = "di",
                 max_depth: int | None = None, indirect_only: bool = False):
    """The process's Renderer for this scene, resolution, pixel filter and integrator
    (its reference and ``ms_per_spp`` depend on them; for ``pt`` on ``max_depth`` and
    ``indirect_only`` too), built and warmed up once.

    Warm-up renders two frames with every pass enabled (mutation too when its kernel
    exists) and a few reference samples, so lazy kernel compilation never lands in
    a timed frame. ``info["independent"]`` is the independent estimator of what the
    integrator estimates (an object with ``reference(spp, seed, frame, batch,
    on_batch)``): the Renderer's own reference estimator for ``di``, the path reference
    (``clrestir.integrators.path.PathReference`` on the Renderer's scene buffers) at the
    same depth for ``pt``. Its wall time per sample is measured by ``run_task``, under
    each task's settings.
    """
    from .pipeline import Renderer

    integrator, max_depth, indirect_only = path_knobs(
        {"integrator": integrator, "max_depth": max_depth, "indirect_only": indirect_only})
    key = (_scene_key(scene_arg), tuple(resolution), device_spec, pixel_filter)
    if integrator == "pt":  # a DI key is what it was
        key += (integrator, max_depth, indirect_only)
    if key in _RENDERERS:
        return _RENDERERS[key]
    scene = load_sweep_scene(scene_arg)
    base = RenderSettings(resolution=tuple(resolution), frames=2, device=device_spec, pixel_filter=pixel_filter)
    if integrator == "pt":
        from .integrators.path import PathReference

        base = base.replace(integrator="pt", max_depth=max_depth, indirect_only=indirect_only)
        r = Renderer(scene, base)
        r.set_settings(base.replace(spatial_neighbors=1))  # temporal is on: every PT pass runs
        r.render(2)
        independent = PathReference(scene, base, device=r.device, data=r.data)
    else:
        r = Renderer(scene, base)
        r.set_settings(base.replace(mutations=1, spatial_neighbors=1))
        r.render(2)
        independent = r
    independent.reference(4, seed=INDEPENDENT_SEED - 1)
    info = {"independent": independent}
    _RENDERERS[key] = (r, info)
    return r, info


def measure_ms_per_spp(r, spp: int = 16, repeats: int = 3) -> float:
    """Median wall ms per spp of ``r.reference`` (``Renderer.reference`` or
    ``PathReference.reference``; G-buffer and readback included)."""
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        r.reference(spp, seed=INDEPENDENT_SEED - 2 - i, batch=spp)
        times.append((time.perf_counter() - t0) * 1e3 / spp)
    return float(np.median(times))


# --------------------------------------------------------------------------- references
def _compute_reference(scene_arg, resolution, frame: int, spp: int, seed: int, device_spec=None, progress=False,
                       pixel_filter: str = "box", integrator: str = "di", max_depth: int | None = None,
                       indirect_only: bool = False):
    """Render the reference mean/stderr (``get_renderer``'s independent estimator of
    ``integrator``) and the primary-hit albedo/normal/seen emission of ``frame``."""
    r, info = get_renderer(scene_arg, resolution, device_spec, pixel_filter, integrator, max_depth, indirect_only)
    bar = None
    on_batch = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spp, desc="reference spp", unit="spp", disable=False)
        state = {"done": 0}

        def on_batch(done):
            bar.update(done - state["done"])
            state["done"] = done

    mean, stderr = info["independent"].reference(spp, seed=seed, frame=frame, batch=64, on_batch=on_batch)
    if bar is not None:
        bar.close()
    aov = r.aovs(frame)
    emission = seen_emission(aov["emission"], integrator, indirect_only)
    return {"mean": mean.astype(np.float32), "stderr": stderr.astype(np.float32),
            "albedo": aov["albedo"].astype(np.float32), "normal": aov["normal"].astype(np.float32),
            "emission": emission.astype(np.float32)}


def _read_reference(path: Path, names: dict, resolution) -> dict | None:
    """A cache entry's arrays, or None (after a one-line warning on stderr) when the
    entry is not a complete, valid reference: unreadable or truncated EXR, missing
    checksum (written by an older clrestir or by another tool), pixels that do not
    match the checksum, a missing channel or the wrong size. Entries are written
    atomically (clrestir.atomic), so a kill mid-write leaves no entry at all; this
    check is for what atomicity cannot rule out (a disk or copy that tore the file)."""
    import sys

    from .imageio import read_exr

    w, h = resolution
    try:
        ch = read_exr(path, verify=True)
        missing = [c for cs in names.values() for c in cs if c not in ch]
        if missing:
            raise ClrestirError(f"{path}: no channel {missing[0]!r}")
        bad = [c for cs in names.values() for c in cs if ch[c].shape != (h, w)]
        if bad:
            raise ClrestirError(f"{path}: channel {bad[0]!r} is {ch[bad[0]].shape}, expected {(h, w)}")
    except ClrestirError as err:
        print(f"clrestir: warning: reference cache entry damaged, recomputing it: {err}", file=sys.stderr)
        return None
    return {k: np.stack([ch[c] for c in cs], -1) for k, cs in names.items()}


def load_or_compute_reference(scene_arg, scene, resolution, frame, spp, cache_dir, device_spec=None,
                              progress=False, compute=None, pixel_filter: str = "box", integrator: str = "di",
                              max_depth: int | None = None, indirect_only: bool = False) -> tuple[dict, Path, bool]:
    """The reference of ``frame`` from the cache, computing and storing it when absent
    (for ``integrator`` ``pt``: the path reference at ``max_depth``/``indirect_only``).

    Returns (arrays, path, was_cached). ``compute`` (a zero-argument callable) replaces
    the local computation, e.g. to run it as a Dask task.
    """
    from .imageio import write_exr

    integrator, max_depth, indirect_only = path_knobs(
        {"integrator": integrator, "max_depth": max_depth, "indirect_only": indirect_only})
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    key = reference_key(scene, resolution, frame, spp, pixel_filter=pixel_filter, integrator=integrator,
                        max_depth=max_depth, indirect_only=indirect_only)
    path = cache_dir / f"{key}.exr"
    names = {"mean": ("R", "G", "B"), "stderr": ("stderr.R", "stderr.G", "stderr.B"),
             "albedo": ("albedo.R", "albedo.G", "albedo.B"), "normal": ("normal.X", "normal.Y", "normal.Z"),
             "emission": ("emission.R", "emission.G", "emission.B")}
    if path.is_file():
        cached = _read_reference(path, names, resolution)
        if cached is not None:
            return cached, path, True
    ref = compute() if compute is not None else _compute_reference(
        scene_arg, resolution, frame, spp, REFERENCE_SEED, device_spec, progress, pixel_filter, integrator,
        max_depth, indirect_only)
    write_exr(path, {c: ref[k][..., i] for k, cs in names.items() for i, c in enumerate(cs)})
    return ref, path, False


# --------------------------------------------------------------------------- one task
def run_task(scene_arg, resolution, settings_dict: dict, frames: int, device_spec=None) -> dict:
    """Render one (configuration, seed) sequence on this process's Renderer.

    Returns the last frame's image, median wall ms per frame and per stage over the
    steady-state frames (frame 0 has no temporal input and is left out when frames > 1),
    device anomaly counts, and an independent-sampling estimate at the spp that fits
    the same wall time per frame (``get_renderer``'s independent estimator: DI's
    reference estimator, or for pt the path reference at the same depth, timed right
    after this task's frames under this task's settings, the ones it then renders with).
    """
    integrator, max_depth, indirect_only = path_knobs(settings_dict)
    r, info = get_renderer(scene_arg, resolution, device_spec, settings_dict.get("pixel_filter", "box"), integrator,
                           max_depth, indirect_only)
    settings = RenderSettings(**settings_dict, resolution=tuple(resolution), frames=frames, device=device_spec)
    r.set_settings(settings.validate())
    results = []
    last = r.render(frames, on_frame=lambda res: results.append((res.wall_ms, dict(res.stage_ms), dict(res.errors),
                                                                 res.acceptance_rate)))
    steady = results[1:] if len(results) > 1 else results
    wall = float(np.median([w for w, *_ in steady]))
    stage_ms = {s: float(np.median([st.get(s, 0.0) for _, st, *_ in steady])) for s in STAGES}
    anomalies = {}
    for _, _, err, _ in results:
        for k, v in err.items():
            anomalies[k] = anomalies.get(k, 0) + v
    acc = [a for *_, a in steady if a is not None]
    # Equal time: spp_equal = wall / ms_per_spp may be fractional; render round(.)>=1
    # samples and let the caller rescale the error by n / spp_equal (an average of n
    # independent samples has variance proportional to 1/n).
    # The baseline is timed here, not once per renderer: its cost depends on the task's
    # settings (DI's reference samples with the task's light_sampler; bvh costs 1.5-1.6x
    # power per spp on city-lights, lamp-hall and city-block at 128^2, 2026-12-18), and
    # timing it right after the frames lets both sides of the ratio see the same load of
    # a shared machine (two runs of PT door-ajar at 128^2, same images bit for bit, gave
    # one configuration 0.70x and 1.92x when its baseline was timed once per process).
    ms_per_spp = measure_ms_per_spp(info["independent"], spp=8)
    spp_equal = wall / ms_per_spp
    n = max(1, int(round(spp_equal)))
    indep, _ = info["independent"].reference(n, seed=INDEPENDENT_SEED + settings.seed, frame=frames - 1)
    return {
        "image": last.image.copy(),
        # the emission this sequence's last frame saw (box filter: its own jitter), for the denoised score
        "emission": seen_emission(r.aovs(frames - 1)["emission"], integrator, indirect_only).copy(),
        "ms_per_frame": wall,
        "stage_ms": stage_ms,
        "anomalies": anomalies,
        "acceptance_rate": float(np.mean(acc)) if acc else None,
        "ms_per_spp": ms_per_spp,
        "spp_equal": spp_equal,
        "independent_spp": n,
        "independent": indep.astype(np.float32),
        "pid": os.getpid(),
    }


# --------------------------------------------------------------------------- scoring
def _correlation_summary(stack: np.ndarray, radius: int) -> float:
    """Mean |correlation| between pixels at distance 1..radius, over seeds."""
    from . import metrics

    corr = metrics.correlation_by_offset(stack, radius)
    prof = metrics.correlation_vs_distance(corr)
    if isinstance(prof, tuple):  # (distances, values)
        dist, vals = (np.asarray(a, float) for a in prof)
    else:
        vals = np.asarray(prof, float)
        dist = np.arange(len(vals), dtype=float)
    sel = (dist >= 1) & (dist <= radius)
    return float(np.mean(np.abs(vals[sel]))) if sel.any() else float("nan")


def score(image, ref: dict, emission=None) -> dict:
    """MSE, relMSE, FLIP and relMSE after OIDN of one image against the reference, and
    its black pixels (``metrics.black_pixel_report``: black and blotch fractions);
    ``emission``: the directly seen emission of ``image``'s frame (default the reference's)."""
    from . import metrics

    emission = ref["emission"] if emission is None else emission
    den = metrics.denoise_reflected(image, emission, albedo=ref["albedo"], normal=ref["normal"])
    return {
        "mse": float(metrics.mse(image, ref["mean"])),
        "relmse": float(metrics.relmse(image, ref["mean"])),
        "flip": float(metrics.flip(image, ref["mean"])),
        "relmse_denoised": float(metrics.relmse(den, ref["mean"])),
        **metrics.black_pixel_report(image, ref["mean"], ref.get("stderr")),
    }


def config_label(config: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in config.items()) or "base"


# --------------------------------------------------------------------------- the sweep
def run_sweep(scene_path_or_scene, grid: dict, frames: int = DEFAULT_FRAMES, seeds: int = 1,
              resolution=DEFAULT_RESOLUTION, out_dir=None, scheduler=None, workers=None, progress=True,
              base: RenderSettings | dict | None = None, reference_spp: int = 1024, cache_dir=None,
              corr_radius: int = 4, device=None) -> list[dict]:
    """Render every configuration of ``grid`` x ``seeds`` seeds and score it.

    Parameters
    ----------
    scene_path_or_scene : path, shipped scene name, or ``Scene``
    grid : {knob: [values]}; the cartesian product is swept. Unknown knobs, bad values
        and knobs that are sweep arguments (resolution, frames, seed) raise
        ClrestirError before any rendering.
    frames : frames per sequence; the last frame is scored against the reference of
        that frame's camera.
    seeds : independent seeds ``base.seed + i``; errors are averaged over seeds and,
        when seeds > 1, the neighbour correlation is measured across them.
    resolution : (width, height) in px.
    out_dir : folder for CSV, Markdown, plots and images (None: no files).
    scheduler, workers : Dask scheduler address, or a LocalCluster of ``workers``
        single-threaded processes; both None runs serially in this process.
    base : settings for the knobs not in the grid (default: the scene's [render]
        table over RenderSettings()). ``base.integrator`` picks the integrator: ``di``
        (ReSTIR DI, the default) or ``pt`` (ReSTIR PT at ``base.max_depth``, with
        ``base.indirect_only``); a grid knob that integrator does not read is an error
        (``check_integrator_knobs``).
    reference_spp : spp of the cached reference (di: independent light+BSDF MIS; pt:
        the path reference, NEE + BSDF sampling with MIS at every vertex, same depth).
    cache_dir : reference cache (default ``$XDG_CACHE_HOME/clrestir/references``).

    Returns
    -------
    list of dict, one per configuration: the grid knobs, ``ms_per_frame`` (median wall
    ms after warm-up), ``ms_<stage>`` (median profiling-event ms), ``mse``, ``relmse``,
    ``flip``, ``relmse_denoised`` (seed means), ``corr`` (seeds > 1), ``efficiency`` =
    1/(relMSE x s per frame), ``pareto``, ``ms_per_spp`` (the independent estimator's,
    median over seeds), ``spp_equal`` = ms_per_frame / ms_per_spp, ``relmse_independent``
    (at equal time, each seed's from its own timings) and ``error_ratio`` =
    relmse_independent / relmse; for pt also
    ``integrator``, ``max_depth`` and ``indirect_only``; and ``images`` (the seeds' last
    frames, not written to the CSV).
    """
    from .scene.model import Scene

    if not isinstance(frames, int) or frames < 1:
        raise ClrestirError(f"frames: must be an integer >= 1, got {frames!r}")
    if not isinstance(seeds, int) or seeds < 1:
        raise ClrestirError(f"seeds: must be an integer >= 1, got {seeds!r}")
    if not isinstance(reference_spp, int) or reference_spp < 2:
        raise ClrestirError(f"reference-spp: must be an integer >= 2, got {reference_spp!r}")
    if scheduler is not None and workers is not None:
        raise ClrestirError("give either a scheduler address or a number of workers, not both")
    resolution = tuple(int(v) for v in resolution)
    scene = load_sweep_scene(scene_path_or_scene)
    if isinstance(base, dict):
        from .settings import settings_from_dict

        base = settings_from_dict(base, "base settings")
    if base is None:
        from .settings import settings_from_dict

        vals = {k: v for k, v in (scene.render_settings or {}).items() if k not in ("resolution", "frames")}
        base = settings_from_dict(vals, f"{scene.source or 'scene'} [render]")
    base = base.replace(resolution=resolution, frames=frames, device=device)
    configs = validate_grid(grid, base)
    integrator, max_depth, indirect_only = path_knobs(base)
    # Tasks get the scene as a path string where we have one (workers load it),
    # otherwise the Scene object itself.
    if isinstance(scene_path_or_scene, Scene):
        scene_arg = scene_path_or_scene
    else:
        scene_arg = scene.source if scene.source and Path(scene.source).exists() else scene
    if out_dir is not None:
        out_dir = Path(out_dir)
        (out_dir / "images").mkdir(parents=True, exist_ok=True)
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    knob_dicts = []
    for c in configs:
        s = dataclasses.asdict(base.replace(**c))
        for k in ("resolution", "frames", "device"):
            s.pop(k)
        knob_dicts.append(s)
    tasks = [(ci, si) for ci in range(len(configs)) for si in range(seeds)]

    from . import distributed

    with distributed.executor(scheduler, workers) as ex:
        ref_frame = frames - 1
        ref, ref_path, _ = load_or_compute_reference(
            scene_arg, scene, resolution, ref_frame, reference_spp, cache_dir, device, progress and ex.local,
            compute=None if ex.local else (lambda: ex.call(_compute_reference, scene_arg, resolution, ref_frame,
                                                           reference_spp, REFERENCE_SEED, device, False,
                                                           base.pixel_filter, integrator, max_depth,
                                                           indirect_only)),
            pixel_filter=base.pixel_filter,  # the reference integrates the pixel as the configurations do
            integrator=integrator, max_depth=max_depth, indirect_only=indirect_only,
        )
        calls = [(run_task, scene_arg, resolution, {**knob_dicts[ci], "seed": base.seed + si}, frames, device)
                 for ci, si in tasks]
        outs = ex.map(calls, progress=progress, desc="configurations x seeds")

    rows = []
    for ci, config in enumerate(configs):
        per_seed = [outs[i] for i, (c, _) in enumerate(tasks) if c == ci]
        scores = [score(o["image"], ref, o.get("emission")) for o in per_seed]
        row = {"config": f"c{ci:02d}", **config}
        if integrator == "pt":  # what was integrated (a DI row is what it was)
            row.update(integrator=integrator, max_depth=max_depth, indirect_only=indirect_only)
        row["label"] = config_label(config)
        row["seeds"] = seeds
        row["ms_per_frame"] = float(np.median([o["ms_per_frame"] for o in per_seed]))
        for st in STAGES:
            row[f"ms_{st}"] = float(np.median([o["stage_ms"][st] for o in per_seed]))
        for k in ("mse", "relmse", "flip", "relmse_denoised", "black_fraction", "blotch_fraction"):
            row[k] = float(np.mean([s[k] for s in scores]))
        row["largest_blotch"] = int(max(s["largest_blotch"] for s in scores))
        if seeds > 1:
            row["corr"] = _correlation_summary(np.stack([o["image"] for o in per_seed]), corr_radius)
        row["efficiency"] = 1.0 / (row["relmse"] * row["ms_per_frame"] * 1e-3) if row["relmse"] > 0 else float("inf")
        from . import metrics

        indep = [metrics.relmse(o["independent"], ref["mean"]) * o["independent_spp"] / o["spp_equal"]
                 for o in per_seed]
        row["ms_per_spp"] = float(np.median([o["ms_per_spp"] for o in per_seed]))
        # the row's equal-time spp from its two medians, so that the table's columns agree
        # (each seed's baseline above used its own frames' ms and its own ms per spp, timed
        # side by side; their spp_equal differ from seed to seed with the machine's load)
        row["spp_equal"] = row["ms_per_frame"] / row["ms_per_spp"]
        row["relmse_independent"] = float(np.mean(indep))
        row["error_ratio"] = row["relmse_independent"] / row["relmse"] if row["relmse"] > 0 else float("inf")
        acc = [o["acceptance_rate"] for o in per_seed if o["acceptance_rate"] is not None]
        row["acceptance_rate"] = float(np.mean(acc)) if acc else float("nan")
        row["anomalies"] = int(sum(sum(o["anomalies"].values()) for o in per_seed))
        row["images"] = [o["image"] for o in per_seed]
        row["workers"] = len({o["pid"] for o in outs})
        rows.append(row)
    for row, p in zip(rows, pareto_mask(rows)):
        row["pareto"] = bool(p)
    if out_dir is not None:
        what = "" if integrator == "di" else (f", ReSTIR PT max depth {max_depth}"
                                              f"{' indirect only' if indirect_only else ''} vs the path reference")
        write_outputs(rows, list(grid), out_dir, ref, ref_path, scene, resolution, frames, reference_spp, what)
    return rows


# --------------------------------------------------------------------------- outputs
CSV_SKIP = ("images",)


def _atomic_text(path: Path, text: str):
    from .atomic import write_text

    write_text(path, text)


def rows_to_csv(rows) -> str:
    cols = [k for k in rows[0] if k not in CSV_SKIP] if rows else []
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items() if k not in CSV_SKIP})
    return buf.getvalue()


def rows_to_markdown(rows, knobs) -> str:
    """A Markdown table: knobs, ms/frame, errors, efficiency, equal-time ratio, Pareto."""
    has_corr = any("corr" in r for r in rows)
    head = ["config", *knobs, "ms/frame", "relMSE", "relMSE (OIDN)", "FLIP", "black px", *(["mean abs corr"] if has_corr else []),
            "efficiency", "equal-time spp", "indep. relMSE", "x lower error", "Pareto"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [r["config"], *(str(r[k]) for k in knobs), f"{r['ms_per_frame']:.1f}", f"{r['relmse']:.4g}",
                 f"{r['relmse_denoised']:.4g}", f"{r['flip']:.4f}", f"{r['black_fraction']:.2%}",
                 *([f"{r['corr']:.3f}"] if has_corr else []),
                 f"{r['efficiency']:.3g}", f"{r['spp_equal']:.1f}", f"{r['relmse_independent']:.4g}",
                 f"{r['error_ratio']:.2f}", "**yes**" if r["pareto"] else ""]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _save_fig(fig, path: Path):
    from .atomic import save_figure

    save_figure(fig, path, format="png", dpi=110, bbox_inches="tight")


def plot_pareto(rows, path: Path, title: str = ""):
    """relMSE vs ms/frame (log-log), Pareto front connected and labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    x = np.array([r["ms_per_frame"] for r in rows])
    y = np.array([r["relmse"] for r in rows])
    p = np.array([r["pareto"] for r in rows], bool)
    ax.scatter(x[~p], y[~p], c="0.6", s=22, label="dominated")
    ax.scatter(x[p], y[p], c="C3", s=36, label="Pareto-optimal", zorder=3)
    order = np.argsort(x[p])
    ax.step(x[p][order], y[p][order], where="post", c="C3", lw=1)
    for r in rows:
        if r["pareto"]:
            ax.annotate(r["config"], (r["ms_per_frame"], r["relmse"]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("ms per frame (median wall, after warm-up)")
    ax.set_ylabel("relMSE of the last frame")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    _save_fig(fig, path)
    plt.close(fig)


def plot_stages(rows, path: Path, title: str = ""):
    """Stacked bars of the per-stage device ms (profiling events) per configuration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.4, 0.35 * len(rows) + 2), 4.0))
    idx = np.arange(len(rows))
    bottom = np.zeros(len(rows))
    for i, st in enumerate(STAGES):
        v = np.array([r[f"ms_{st}"] for r in rows])
        ax.bar(idx, v, bottom=bottom, label=st, color=f"C{i}")
        bottom += v
    ax.plot(idx, [r["ms_per_frame"] for r in rows], "k_", ms=10, label="wall / frame")
    ax.set_xticks(idx, [r["config"] for r in rows], rotation=90, fontsize=7)
    ax.set_ylabel("ms (median over frames)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncols=4)
    _save_fig(fig, path)
    plt.close(fig)


def write_outputs(rows, knobs, out_dir: Path, ref, ref_path, scene, resolution, frames, reference_spp, what=""):
    """results.csv, results.md, pareto.png, stages.png, images/<config>.exr|png, reference.png
    (``what``: words the title adds after the reference's spp)."""
    from .imageio import rgb_channels, write_exr, write_png

    out_dir = Path(out_dir)
    for r in rows:
        write_exr(out_dir / "images" / f"{r['config']}.exr", rgb_channels(r["images"][0]))
        write_png(out_dir / "images" / f"{r['config']}.png", r["images"][0])
    write_png(out_dir / "reference.png", ref["mean"])
    _atomic_text(out_dir / "results.csv", rows_to_csv(rows))
    name = Path(scene.source).parent.name if scene.source else "scene"
    title = f"{name} {resolution[0]}x{resolution[1]}, {frames} frames, reference {reference_spp} spp{what}"
    legend = "\n".join(f"- `{r['config']}`: {r['label']}" for r in rows)
    _atomic_text(out_dir / "results.md", f"# Sweep: {title}\n\n{rows_to_markdown(rows, knobs)}\n{legend}\n\n"
                                         f"Reference: `{ref_path}`\n")
    plot_pareto(rows, out_dir / "pareto.png", title)
    plot_stages(rows, out_dir / "stages.png", title)
