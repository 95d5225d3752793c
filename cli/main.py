"""The `clrestir` command line: thin click commands over the Python API.

Every render knob of ``clrestir.settings.RenderSettings`` is an option with the
same name (``initial_light_candidates`` <-> ``--initial-light-candidates``).
Errors a user can act on print one line and exit 2; an unexpected exception (an
OpenCL error included) prints one line naming what failed and exits 1; ``--debug``
shows the traceback instead. Output locations are checked before any work. Ctrl-C
(SIGINT) exits 130 and SIGTERM exits 143 (128 + the signal number, as a shell reports
it); both run the same cleanup, so no partial or temporary output file is left
(clrestir.atomic: every file is complete or absent). A write error (full disk,
read-only or unwritable folder) is one line naming the file and the cause, exit 2. Success prints only the "wrote ..."
line; ``--verbose`` (or ``CLRESTIR_VERBOSE=1``) adds the device and kernel build logs.
"""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import click

from clrestir.errors import ClrestirError
from clrestir import knobs
from clrestir.settings import KNOBS, RenderSettings

DEFAULTS = RenderSettings()
_DEBUG = {"on": False}
_EXIT_BY_SIGNAL = {"code": None}  # set by _interrupted: main() then exits at once


def _fail(msg: str, code: int = 2):
    click.echo(f"clrestir: error: {msg}", err=True)
    sys.exit(code)


def _parse_vec3(text: str, name: str):
    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise ClrestirError(f"--{name}: expected x,y,z numbers, got {text!r}") from None
    if len(v) != 3:
        raise ClrestirError(f"--{name}: expected three comma-separated numbers, got {text!r}")
    return v


def _parse_resolution(text: str):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ClrestirError(f"--resolution: expected WxH like 512x512, got {text!r}") from None
    if w < 1 or h < 1:
        raise ClrestirError(f"--resolution: width and height must be >= 1, got {text!r}")
    return (w, h)


def knob_option(name: str):
    """The click option of one render knob of ``clrestir.knobs.KNOBS``: a flag pair for
    booleans, a choice for knobs with choices, a typed option otherwise; help and
    default from the table."""
    k = knobs.BY_NAME[name]
    opt = "--" + k.option
    shown = f"{k.help} [default: {k.shown_default}]"
    if isinstance(k.default, bool):
        return click.option(f"{opt}/--no-{k.option}", k.name, default=None, help=shown)
    if k.choices is not None:
        return click.option(opt, k.name, type=click.Choice(list(k.choices)), default=None, help=shown)
    return click.option(opt, k.name, type=type(k.default), default=None, help=shown)


def knob_options(f):
    """Add one click option per render knob (except resolution and device, which
    scene_options handles)."""
    for k in reversed(knobs.KNOBS):
        if k.name not in ("resolution", "device"):
            f = knob_option(k.name)(f)
    return f


def scene_options(f):
    f = click.option("--fov", type=float, default=None, help="vertical field of view, degrees")(f)
    f = click.option("--camera-up", default=None, help="x,y,z")(f)
    f = click.option("--camera-target", default=None, help="x,y,z")(f)
    f = click.option("--camera-origin", default=None, help="x,y,z")(f)
    f = click.option("--resolution", default=None, help="WxH, e.g. 512x512")(f)
    f = click.option("--device", default=None, help="OpenCL device: 'P:D' index or a name substring")(f)
    return f


def resolve_scene_path(scene: str) -> Path:
    p = Path(scene)
    if p.exists():
        return p
    from clrestir.scene.catalog import shipped_scenes

    for s in shipped_scenes():
        if s.name == scene:
            return Path(s.path)
    raise ClrestirError(f"{scene}: no such file, and no shipped scene of that name (see `clrestir scenes`)")


def load_scene_and_settings(scene: str, kw: dict):
    """Scene from a path or shipped name, with CLI camera overrides; settings from
    the scene's [render] table overlaid by the CLI knobs that were given."""
    from clrestir.scene import Camera, load_scene
    from clrestir.scene.model import default_camera

    path = resolve_scene_path(scene)
    sc = load_scene(path)
    cam_keys = ("camera_origin", "camera_target", "camera_up", "fov")
    if any(kw.get(k) is not None for k in cam_keys):
        base = sc.camera or default_camera(sc)
        sc.camera = Camera(
            origin=_parse_vec3(kw["camera_origin"], "camera-origin") if kw.get("camera_origin") else base.origin,
            target=_parse_vec3(kw["camera_target"], "camera-target") if kw.get("camera_target") else base.target,
            up=_parse_vec3(kw["camera_up"], "camera-up") if kw.get("camera_up") else base.up,
            fov=kw["fov"] if kw.get("fov") is not None else base.fov,
        )
        sc.camera_path = None
    values = dict(getattr(sc, "render_settings", None) or {})
    if sc.resolution:
        values["resolution"] = tuple(sc.resolution)
    if sc.frames:
        values["frames"] = sc.frames
    if kw.get("resolution"):
        values["resolution"] = _parse_resolution(kw["resolution"])
    for k in KNOBS:
        if k != "resolution" and kw.get(k) is not None:
            values[k] = kw[k]
    settings = DEFAULTS.replace(**values, device=kw.get("device"))  # re-resolves the integrator's defaults
    return path, sc, settings.validate()


def _one_line(text: str) -> str:
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    return lines[0] if lines else ""


def _unexpected(err: BaseException, command: str) -> str:
    """One line for an exception we did not anticipate: the command, the kind of
    failure and its message (OpenCL errors name the API call and the status)."""
    try:
        import pyopencl as cl

        opencl = isinstance(err, cl.Error)
    except ImportError:  # pragma: no cover - pyopencl is a dependency
        opencl = False
    what = "OpenCL error" if opencl else f"unexpected {type(err).__name__}"
    msg = _one_line(err) or "(no message)"
    return f"{command}: {what}: {msg} (run `clrestir --debug {command} ...` for the traceback)"


def _on_sigterm(signum, frame):
    from clrestir.atomic import Terminated

    raise Terminated()


def _interrupted(err: BaseException):
    """Exit after SIGINT (130) or SIGTERM (143); every atomic write has already
    removed its temporary on the way here. Further signals are ignored, so a second
    Ctrl-C cannot turn the exit into a traceback."""
    from clrestir import atomic

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    atomic.discard_all()
    term = isinstance(err, atomic.Terminated) or isinstance(err.__context__, atomic.Terminated)
    what = "terminated (SIGTERM)" if term else "interrupted"
    click.echo(f"clrestir: {what}; no partial output left", err=True)
    _EXIT_BY_SIGNAL["code"] = 143 if term else 130
    sys.exit(_EXIT_BY_SIGNAL["code"])


def _verbose() -> bool:
    return os.environ.get("CLRESTIR_VERBOSE", "") not in ("", "0")


class Main(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise  # click's own: handled in main()
        except ClrestirError as err:
            if _DEBUG["on"]:
                raise
            _fail(_one_line(err))
        except KeyboardInterrupt as err:
            _interrupted(err)
        except MemoryError:
            if _DEBUG["on"]:
                raise
            _fail("out of host memory")
        except Exception as err:  # noqa: BLE001  anything else: one line, not a traceback
            if _DEBUG["on"]:
                raise
            _fail(_unexpected(err, ctx.invoked_subcommand or "clrestir"), 1)


@click.group(cls=Main)
@click.option("--debug", is_flag=True, help="show tracebacks")
@click.option("--verbose", is_flag=True, help="also print the device and the kernel build logs "
              "(same as CLRESTIR_VERBOSE=1); logs always go to build.log in the cache folder")
def cli(debug, verbose):
    """clrestir: ReSTIR DI with MCMC mutations on OpenCL."""
    _DEBUG["on"] = debug
    if verbose:
        os.environ["CLRESTIR_VERBOSE"] = "1"  # read by clrestir.program at each build


@cli.command()
def info():
    """List OpenCL platforms and devices, and the kernel cache folder."""
    from clrestir.device import get_device, info_lines

    for line in info_lines():
        click.echo(line)
    try:
        d = get_device()
    except ClrestirError as err:
        _fail(str(err))
    click.echo(f"default device: {d.describe()}")
    if d.note:
        click.echo(f"note: {d.note}")


AOVS = ("position", "geo_normal", "normal", "albedo", "metallic", "roughness", "emission", "depth", "motion", "triangle")


def _output_paths(output: str | None, scene_path: Path, suffix: str = "") -> tuple[Path, Path]:
    """The .exr and .png paths, both checked writable (before any work)."""
    from clrestir.imageio import check_output_file, check_output_folder

    if output is None:
        stem = scene_path.parent.name if scene_path.name == "scene.toml" else scene_path.stem
        out = Path("out") / f"{stem}{suffix}.exr"
        check_output_folder(out.parent)
        out.parent.mkdir(exist_ok=True)
    else:
        out = Path(output)
        if out.is_dir():
            raise ClrestirError(f"{out}: is a folder, not a file name")
    if out.suffix.lower() not in (".exr", ".png"):
        raise ClrestirError(f"{out}: output must end in .exr or .png")
    exr, png = out.with_suffix(".exr"), out.with_suffix(".png")
    check_output_file(exr)
    check_output_file(png)
    return exr, png


def _describe_device(r) -> None:
    if _verbose():
        click.echo(f"device: {r.device.describe()}", err=True)
    if r.device.note and _verbose():
        click.echo(f"note: {r.device.note}", err=True)


def _aov_channels(aovs: dict, names) -> dict:
    chans = {}
    comp = {1: ("Y",), 2: ("X", "Y"), 3: ("X", "Y", "Z")}
    rgb_like = {"albedo", "emission"}
    for n in names:
        a = aovs[n]
        c = a.shape[-1]
        labels = ("R", "G", "B") if n in rgb_like else comp[c]
        for i, lab in enumerate(labels):
            chans[f"{n}.{lab}"] = a[..., i]
    return chans


@cli.command()
@click.argument("scene")
@click.option("-o", "--output", default=None, help="output .exr (a .png preview is written beside it)")
@click.option("--aov", "aov", multiple=True, help=f"extra channels: {', '.join(AOVS)}, or 'all'")
@click.option("--every-frame", is_flag=True, help="also write every frame as NAME.####.exr/png")
@click.option("--exposure", type=float, default=0.0, help="PNG exposure, stops")
@click.option("--gbuffer-only", is_flag=True, help="write only the G-buffer AOVs (no lighting)")
@scene_options
@knob_options
def render(scene, output, aov, every_frame, exposure, gbuffer_only, **kw):
    """Render SCENE (a .toml/.gltf/.glb/.obj/.ply file or a shipped scene name).

    The default knobs give an unbiased estimate of every pixel's emitted + direct
    light, with visibility-aware reuse (temporal, spatial and mutation targets include
    visibility). A knob whose help says BIASED, constant MIS, or visibility used in
    one stage but not in the later ones make it biased (clrestir.knobs.bias_status)."""
    from tqdm import tqdm

    from clrestir.imageio import rgb_channels, write_exr, write_png
    from clrestir.pipeline import Renderer

    names = AOVS if "all" in aov else tuple(aov)
    bad = [n for n in names if n not in AOVS]
    if bad:
        raise ClrestirError(f"--aov: unknown channel {bad[0]!r}; choose from {', '.join(AOVS)} or 'all'")
    path, sc, settings = load_scene_and_settings(scene, kw)
    exr, png = _output_paths(output, path)
    r = Renderer(sc, settings)
    _describe_device(r)
    aovs = r.aovs(0) if (names or gbuffer_only) else {}
    if gbuffer_only:
        names = names or AOVS
        write_exr(exr, _aov_channels(aovs, names))
        write_png(png, np.abs(aovs["normal"]) if "normal" in aovs else aovs["albedo"])
        click.echo(f"wrote {exr} and {png}", err=True)
        return
    bar = tqdm(total=settings.frames, desc="frames", unit="frame", file=sys.stderr, disable=None)
    last = None

    def on_frame(res):
        bar.update(1)
        bar.set_postfix(ms=f"{res.wall_ms:.0f}")
        if every_frame:
            stem = exr.with_suffix("")
            write_exr(f"{stem}.{res.frame:04d}.exr", rgb_channels(res.image))
            write_png(f"{stem}.{res.frame:04d}.png", res.image, exposure)

    last = r.render(settings.frames, on_frame)
    bar.close()
    chans = rgb_channels(last.image)
    if names:
        chans.update(_aov_channels(r.aovs(settings.frames - 1), names))
    write_exr(exr, chans)
    write_png(png, last.image, exposure)
    errs = {k: v for k, v in r.error_totals.items() if v}
    if errs:
        click.echo(f"warning: device anomaly counters: {errs}", err=True)
    click.echo(f"wrote {exr} and {png} ({settings.resolution[0]}x{settings.resolution[1]}, {settings.frames} frames, "
               f"last frame {last.wall_ms:.0f} ms)", err=True)


@cli.command()
@click.argument("scene")
@click.option("--spp", type=click.IntRange(min=1), default=256, show_default=True)
@click.option("-o", "--output", default=None)
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True)
@click.option("--frame", type=click.IntRange(min=0), default=0, show_default=True, help="camera of this frame")
@click.option("--exposure", type=float, default=0.0)
@click.option("--integrator", type=click.Choice(["direct", "path"]), default="direct", show_default=True,
              help="direct: emitted + direct light (light+BSDF MIS); path: a path tracer with NEE and MIS at every "
                   "vertex, paths up to --max-depth segments")
@click.option("--rr-depth", type=click.IntRange(min=0), default=0, show_default=True,
              help="path: Russian roulette from the vertex this many segments from the eye on (0: off, as a "
                   "reference should be)")
@click.option("--at-frame-hits", is_flag=True,
              help="direct: every sample at the primary hits that frame --frame of `clrestir render` (same "
                   "scene options and --seed) traces, not over the pixel: what that frame's estimators "
                   "estimate given its camera rays, to tell their black pixels from the box filter's coverage")
@knob_option("max_depth")
@knob_option("indirect_only")
@knob_option("pixel_filter")
@scene_options
def reference(scene, spp, output, seed, frame, exposure, integrator, rr_depth, at_frame_hits, **kw):
    """Reference estimator: independent samples, no reuse (mean and stderr per pixel)."""
    from tqdm import tqdm

    from clrestir.imageio import rgb_channels, write_exr, write_png
    from clrestir.pipeline import Renderer

    if integrator == "direct":  # the path-only options would be silently ignored
        given = [o for o, v in (("--max-depth", kw.get("max_depth")), ("--indirect-only", kw.get("indirect_only")),
                                ("--rr-depth", rr_depth or None)) if v is not None]
        if given:
            raise ClrestirError(f"{given[0]}: only with --integrator path")
    elif at_frame_hits:
        raise ClrestirError("--at-frame-hits: only with --integrator direct")
    path, sc, settings = load_scene_and_settings(scene, kw)
    exr, png = _output_paths(output, path, "-reference")
    if integrator == "path":
        from clrestir.integrators.path import PathReference

        r = PathReference(sc, settings)
        run = dict(rr_depth=rr_depth)
    else:
        # --at-frame-hits: the render's --seed rotates its sub-pixel offsets, so the
        # G-buffer is traced with that seed
        r = Renderer(sc, settings.replace(mutations=0, **({"seed": seed} if at_frame_hits else {})))
        run = {"at_frame_hits": at_frame_hits}
    _describe_device(r)
    bar = tqdm(total=spp, desc="spp", file=sys.stderr, disable=None)
    state = {"done": 0}

    def on_batch(done):
        bar.update(done - state["done"])
        state["done"] = done

    mean, stderr = r.reference(spp, seed=seed, frame=frame, on_batch=on_batch, **run)
    bar.close()
    chans = rgb_channels(mean.astype(np.float32))
    chans.update(rgb_channels(stderr.astype(np.float32), "stderr"))
    write_exr(exr, chans)
    write_png(png, mean, exposure)
    errs = {k: v for k, v in r.error_totals.items() if v}
    if errs:
        click.echo(f"warning: device anomaly counters: {errs}", err=True)
    what = (f", path, max depth {settings.max_depth}{', indirect only' if settings.indirect_only else ''}"
            if integrator == "path" else f", at frame {frame}'s primary hits" if at_frame_hits else "")
    click.echo(f"wrote {exr} and {png} ({spp} spp{what})", err=True)


@cli.command()
def scenes():
    """List the shipped scenes with triangle and emitter counts."""
    from clrestir.scene import load_scene
    from clrestir.scene.catalog import scene_stats, shipped_scenes

    for s in shipped_scenes():
        sc = load_scene(s.path)
        st = scene_stats(sc)
        click.echo(f"{s.name:22s} {st['triangles']:>9d} tris {st['emissive_triangles']:>7d} emissive "
                   f"{st['punctual_lights']:>3d} punctual  {s.description}")


@cli.command()
@click.argument("scene")
@click.option("--grid", "grid", multiple=True, metavar="KNOB=V1,V2,...",
              help="a knob and its values; repeat for a cartesian product")
@click.option("--seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="independent seeds per configuration (>1 adds the neighbour correlation)")
@click.option("--reference-spp", type=click.IntRange(min=2), default=1024, show_default=True,
              help="spp of the cached high-spp reference")
@click.option("--corr-radius", type=click.IntRange(min=1), default=4, show_default=True,
              help="mean |corr| over pixel distances 1..r (seeds > 1)")
@click.option("-o", "--output", "out_dir", default=None, help="output folder [default: out/sweep-SCENE]")
@click.option("--scheduler", default=None, help="Dask scheduler address: one task per configuration x seed")
@click.option("--workers", type=click.IntRange(min=1), default=None, help="start a Dask LocalCluster of N processes")
@click.option("--cache-dir", default=None, help="reference cache [default: $XDG_CACHE_HOME/clrestir/references]")
@click.option("--no-progress", is_flag=True)
@scene_options
@knob_options
def sweep(scene, grid, seeds, reference_spp, corr_radius, out_dir, scheduler, workers, cache_dir, no_progress, **kw):
    """Speed vs accuracy over a grid of knobs on SCENE (default 128x128, 8 frames).

    Other knob options set the values the grid does not vary. --integrator pt sweeps
    ReSTIR PT at --max-depth (and --indirect-only) against the path reference of the
    same depth; a knob PT does not read is an error there."""
    from clrestir.sweep import DEFAULT_FRAMES, DEFAULT_RESOLUTION, check_integrator_knobs, parse_grid, run_sweep

    grid_dict = parse_grid(grid)
    if scheduler is not None and workers is not None:
        raise ClrestirError("--scheduler and --workers: give one of them")
    frames = kw["frames"] if kw.get("frames") is not None else DEFAULT_FRAMES
    if not kw.get("resolution"):
        kw["resolution"] = "{}x{}".format(*DEFAULT_RESOLUTION)
    path, sc, base = load_scene_and_settings(scene, kw)
    check_integrator_knobs(base.integrator, [k for k in KNOBS if kw.get(k) is not None], where="--", settings=base)
    if out_dir is None:
        stem = path.parent.name if path.name == "scene.toml" else path.stem
        out_dir = str(Path("out") / f"sweep-{stem}")
    from clrestir.imageio import check_output_folder

    check_output_folder(out_dir)
    if cache_dir is not None:
        check_output_folder(cache_dir)
    rows = run_sweep(sc, grid_dict, frames=frames, seeds=seeds, resolution=base.resolution, out_dir=out_dir,
                     scheduler=scheduler, workers=workers, progress=not no_progress, base=base,
                     reference_spp=reference_spp, cache_dir=cache_dir, corr_radius=corr_radius, device=base.device)
    best = max(rows, key=lambda r: r["efficiency"])
    click.echo(f"wrote {out_dir}/results.csv, results.md, pareto.png, stages.png and images/ "
               f"({len(rows)} configurations x {seeds} seeds); most efficient: {best['config']} ({best['label']}), "
               f"{best['error_ratio']:.1f}x lower relMSE than independent sampling at equal time", err=True)


def _knob_options_except_mutations(f):
    """knob_options without --mutations: the covariance command takes a list there."""
    f = knob_options(f)
    f.__click_params__ = [p for p in f.__click_params__ if p.name != "mutations"]
    return f


@cli.command()
@click.argument("scene")
@click.option("--seeds", type=click.IntRange(min=2), default=16, show_default=True, help="independent seeds per setting")
@click.option("--mutations", "mutation_list", default=None,
              help="comma-separated mutation counts to compare [default: 0,1,4]")
@click.option("--reference-spp", type=click.IntRange(min=1), default=1024, show_default=True)
@click.option("-o", "--output", "out_dir", default=None, help="output folder [default: out/covariance-SCENE]")
@click.option("--no-denoise", is_flag=True, help="skip the OIDN-denoised errors")
@scene_options
@_knob_options_except_mutations
def covariance(scene, seeds, mutation_list, reference_spp, out_dir, no_denoise, **kw):
    """Per-pixel variance, pixel-pair correlation vs offset and errors over seeds,
    per mutation count (see docs/covariance.md). --frames sets the sequence length.
    --integrator pt measures ReSTIR PT at --max-depth against the path reference."""
    from clrestir.covariance import run_covariance
    from clrestir.sweep import check_integrator_knobs

    resolution = kw.pop("resolution", None)
    path, sc, settings = load_scene_and_settings(scene, kw)
    check_integrator_knobs(settings.integrator, [k for k in KNOBS if kw.get(k) is not None], where="--",
                           settings=settings)
    if mutation_list is None:
        mutation_list = "0,1,4"
    try:
        muts = [int(x) for x in mutation_list.split(",") if x.strip()]
    except ValueError:
        raise ClrestirError(f"--mutations: expected comma-separated integers, got {mutation_list!r}") from None
    if resolution:
        settings = settings.replace(resolution=_parse_resolution(resolution)).validate()
    stem = path.parent.name if path.name == "scene.toml" else path.stem
    out = Path(out_dir) if out_dir else Path("out") / f"covariance-{stem}"
    from clrestir.imageio import check_output_folder

    check_output_folder(out)
    rows = run_covariance(sc, settings, seeds=seeds, frames=settings.frames, mutations=muts,
                          reference_spp=reference_spp, out_dir=out, name=scene, denoiser=not no_denoise)
    for r in rows:
        click.echo(f"k={r['mutations']}: var {r['mean_variance']:.4g}  corr|d|<=2 {r['corr_near']:.4f} "
                   f"± {r['corr_near_se']:.4f}  MSE {r['mse']:.4g}  OIDN MSE {r['denoise_mse'] or float('nan'):.4g}",
                   err=True)
    click.echo(f"wrote {out}/covariance.csv, summary.md, correlation_vs_distance.png, image_grid.png", err=True)


import numpy as np  # noqa: E402  (used by commands; kept out of click's import path)


def main():
    try:
        _main()
    except SystemExit:
        code = _EXIT_BY_SIGNAL["code"]
        if code is None:
            raise
        # Interrupted: leave now, with that status. Interpreter shutdown is skipped on
        # purpose: after some interrupts (about 1 in 8 of an interrupted tiny sweep)
        # CPython's shutdown ended the process by SIGINT (exit -2, no traceback) after
        # "interrupted" was printed, most likely because the KeyboardInterrupt had
        # passed through an extension's PyRun_String (pybind11's py::eval), which
        # flags it as unhandled. Temporaries are gone already (_interrupted).
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _main():
    # standalone_mode=False: click's usage errors come back as exceptions, so they can
    # be printed as the one-line "clrestir: error: ..." every other bad input gets
    # (click's own format is a three-line usage block).
    # SIGTERM (a scheduler, `kill`, a container stop) raises like Ctrl-C, so the same
    # cleanup runs; without this handler Python would die on the spot.
    signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        rv = cli.main(prog_name="clrestir", standalone_mode=False)
        # Done and reported: a signal from here on would only turn the success into
        # an exit by signal during interpreter shutdown.
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
    except click.UsageError as err:
        if type(err).__name__ == "NoArgsIsHelpError" and err.ctx is not None:
            click.echo(err.ctx.get_help())  # a bare `clrestir`: the help is the answer
            sys.exit(err.exit_code)
        where = err.ctx.command_path if err.ctx is not None else "clrestir"
        msg = err.format_message().rstrip(".")
        click.echo(f"clrestir: error: {where}: {msg}; see `{where} --help`", err=True)
        sys.exit(err.exit_code)
    except click.ClickException as err:
        _fail(err.format_message(), err.exit_code)
    except click.Abort as err:  # an interrupt outside a command (click wraps it)
        _interrupted(err)
    except KeyboardInterrupt as err:
        _interrupted(err)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":
    main()
