"""Every render knob, declared once.

One row per knob: its name (the same in the Python API, the scene file's ``[render]``
table and the CLI: ``initial_light_candidates`` <-> ``--initial-light-candidates``),
its default, its help (meaning, unit, cost: what ``clrestir render --help`` shows), its
validation limits or choices, and the parameter-struct fields the kernels read it from
(``"argument.field"``: a struct of ``clrestir.layout.PARAMS`` named by the kernel
argument that carries it, ``params`` for the frame, ``spatial``, ``mutation``, ... for a
stage) with the converter that fills them. ``clrestir.settings.RenderSettings`` is
built from this table, ``RenderSettings.validate`` checks every row's limits, the CLI
makes one option per row, and the renderer fills the parameter structs from the rows
that name fields (``param_values``). A new knob is one row here plus the kernel code
that reads its field (and the field in its stage's struct in ``clrestir/layout.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from .layout import CONSTANTS, MIS_MODES, PARAMS, PIXEL_FILTERS

#: ``pixel_jitter`` values (clrestir.pipeline.jitter_frame).
PIXEL_JITTERS = ("frame", "fixed")

#: k per reservoir sample and frame; 2^20 steps (a frame of hours at 512^2) keeps the
#: mutation pass's per-work-group sums of 64 items within 32 bits.
MAX_MUTATIONS = 1 << 20
#: Spatial neighbours per pixel: the kernels hold them in fixed arrays of this size.
MAX_NEIGHBORS = CONSTANTS["CLR_MAX_NEIGHBORS"]

STEP_KERNELS = {"gaussian": CONSTANTS["CLR_STEP_GAUSSIAN"], "exponential": CONSTANTS["CLR_STEP_EXPONENTIAL"]}
#: fixed: the walk's scale is mutation_step in (u, v); adaptive: mutation_adaptive_step
#: times the BSDF lobe's width over the emitter's angular size (kernels/restir/di/mutation.h).
#: PT's walk is in primary sample space and has only the fixed scale.
STEP_MODES = {"fixed": CONSTANTS["CLR_STEP_MODE_FIXED"], "adaptive": CONSTANTS["CLR_STEP_MODE_ADAPTIVE"]}
#: Spatial reuse rounds per frame: each one a full pass over the image.
MAX_SPATIAL_ROUNDS = 16
#: on-read: inside spatial reuse every borrowed copy gets the receiver's own chain,
#: targeting the neighbour's p-hat; on-read-receiver: the same, targeting the
#: receiver's p-hat (kernels/restir/di/mutation.h, "On-read mutation"); on-read-all: as
#: on-read, and the pixel's own (canonical) sample gets a chain too.
MUTATION_PLACEMENTS = ("after-temporal", "before-temporal", "after-spatial", "on-read", "on-read-receiver",
                       "on-read-all")
INF = float("inf")
#: light_sampler: the source of light candidates (kernels/scene/light_bvh.h).
LIGHT_SAMPLERS = {"power": CONSTANTS["CLR_LIGHT_SAMPLER_POWER"], "bvh": CONSTANTS["CLR_LIGHT_SAMPLER_BVH"]}
#: The integrators a renderer can run (clrestir.integrators.INTEGRATORS maps each to its class).
INTEGRATORS = ("di", "pt")


def _read_target(placement: str, features) -> int:
    """MutationParams.read_target of a placement: which p-hat the on-read chains target,
    and whether the canonical sample gets a chain (kernels/restir/di/mutation.h)."""
    target = CONSTANTS["CLR_READ_TARGET_RECEIVER" if placement == "on-read-receiver" else "CLR_READ_TARGET_NEIGHBOR"]
    return target | (CONSTANTS["CLR_READ_CANONICAL"] if placement == "on-read-all" else 0)


def _bsdf_candidates(n: int, features) -> int:
    """N_B as the kernel sees it: BSDF rays can only find triangle emitters, so 0 for a
    scene without them (the mixture pdf of initial.cl then has no BSDF term)."""
    return n if features["CLR_LIGHT_KINDS"] & CONSTANTS["CLR_LIGHT_KIND_TRIANGLES"] else 0


def _min_depth(indirect_only: bool, features) -> int:
    """PtParams.min_depth: the shortest path ReSTIR PT counts, in vertices after the
    camera (3 leaves out the emitters seen and direct light)."""
    return 3 if indirect_only else 1


@dataclass(frozen=True)
class Knob:
    """One runtime knob.

    name : the settings field (``--name-with-dashes`` on the command line).
    default : default value; its type is the knob's type (bool, int, float, str, tuple).
    help : meaning, unit and cost, one line.
    low, high : inclusive limits of a number (None: unbounded on that side).
    choices : the allowed strings of a str knob; a dict maps each to its device value.
    param : the field the kernels read, as ``"argument.field"`` (a struct of
        ``layout.PARAMS`` and its field), a tuple of them for a knob that several stages
        read, or None for a host-side knob.
    to_param : (value, features) -> field value, ``features`` being the scene build's
        ``CLR_*`` defines (``SceneData.features``); default: int() for bools,
        ``choices[value]`` for dict choices, the value itself otherwise. A dict
        {"argument.field": converter} gives the fields that need their own converter
        (a knob that two integrators read in different forms); the others take the default.
    note : words after the upper limit in its error message (" per frame").
    integrator_defaults : {integrator: default} where an integrator's default differs
        from ``default`` (which is di's): a knob that two integrators read with
        different measured optima (the mutation defaults, docs/speed-accuracy.md
        "Mutation defaults"). RenderSettings resolves it from its own ``integrator``.
    """

    name: str
    default: Any
    help: str
    low: float | None = None
    high: float | None = None
    choices: tuple | dict | None = None
    param: str | tuple[str, ...] | None = None
    to_param: Callable | dict | None = None
    note: str = ""
    integrator_defaults: dict | None = None

    def default_for(self, integrator: str):
        """The default under ``integrator``."""
        return (self.integrator_defaults or {}).get(integrator, self.default)

    @property
    def shown_default(self) -> str:
        """The default as help shows it: ``0.9 (pt: 0.1)``."""
        extra = "".join(f"; {i}: {v}" for i, v in (self.integrator_defaults or {}).items())
        return f"{self.default}{extra}"

    @property
    def option(self) -> str:
        return self.name.replace("_", "-")

    @property
    def targets(self) -> tuple[str, ...]:
        """The ``"argument.field"`` names of ``param`` (none for a host-side knob)."""
        return (self.param,) if isinstance(self.param, str) else tuple(self.param or ())

    def device_value(self, value, features=None, target: str | None = None):
        """The value the kernels see in ``param`` (in its field ``target``, for a
        ``to_param`` per field)."""
        conv = self.to_param.get(target) if isinstance(self.to_param, dict) else self.to_param
        if conv is not None:
            return conv(value, features)
        if isinstance(self.choices, dict):
            return self.choices[value]
        if isinstance(self.default, bool):
            return int(value)
        return value


# The table. Order is the CLI's and the help's.
KNOBS: tuple[Knob, ...] = (
    Knob("integrator", "di", "what renders the frames: di (ReSTIR DI with MCMC mutations: emitted + direct "
         "light) | pt (ReSTIR PT: path reuse with the hybrid shift, clrestir.integrators.pt)",
         choices=INTEGRATORS),
    Knob("resolution", (512, 512), "(width, height) [px]"),
    Knob("frames", 8, "frames in the sequence; the last is the result", low=1),
    Knob("seed", 0, "user seed, hashed with pixel, frame, pass and dimension", low=0, param="params.seed"),
    Knob("initial_light_candidates", 8, "N_L per pixel and sample; cost ~ N_L target evaluations", low=0,
         param="initial.light_candidates"),
    Knob("initial_bsdf_candidates", 1, "N_B per pixel and sample; cost ~ N_B rays (emitter BVH)", low=0,
         param="initial.bsdf_candidates", to_param=_bsdf_candidates),
    Knob("visibility_reuse", False, "one shadow ray on the initial pick, occluded picks dropped: the biased fast "
         "variant; BIASED unless temporal, spatial and mutation visibility are on (the default; then their MIS "
         "weights know the dropped samples and the image is the same)",
         param="initial.visibility_reuse"),
    # Disocclusion boost (kernels/passes/di/initial.cl): more light candidates where the
    # history test of temporal reuse fails, decided from the G-buffers alone.
    Knob("disocclusion_light_candidates", 0, "N_L for a pixel whose temporal reuse finds no history (a "
         "disocclusion, RTXDI's boost), used when larger than initial_light_candidates; 0: off; cost ~ those "
         "pixels' share x the extra candidates; unbiased (the choice reads only the G-buffers); di only", low=0,
         param="initial.disocclusion_light_candidates"),
    # Candidate visibility (kernels/passes/di/initial.cl): the initial RIS targets
    # p-hat V, so the pick is visible whenever any candidate is.
    Knob("candidate_visibility", False, "one shadow ray per initial candidate (N_L + N_B rays per pixel and "
         "sample), resampled with target p-hat V: the pick is visible whenever a candidate is; unbiased "
         "with temporal/spatial/mutation visibility on (the defaults), BIASED with temporal or spatial reuse "
         "whose visibility is off (their MIS weights ignore the shrunk support, as for visibility_reuse)",
         param="initial.candidate_visibility"),
    # Visibility-aware unbiased reuse (kernels/restir/di/gris.h): every target a combine
    # evaluates, p-hat_j(x) at the receiver and in the MIS weights, becomes p-hat_j(x) V_j(x).
    Knob("temporal_visibility", True, "re-validate the history's sample with a shadow ray (occluded: target 0) "
         "and include V in temporal reuse's MIS weights; 2-4 rays per pixel; unbiased together with "
         "spatial_visibility (or no spatial reuse) and mutation_visibility (or no mutations)",
         param="temporal.visibility"),
    Knob("spatial_visibility", True, "include V in spatial reuse's targets and MIS weights (RTXDI's ray-traced "
         "bias correction): 2 rays per neighbour (pairwise), n + n^2 (balance); unbiased together with "
         "temporal_visibility (or no temporal reuse) and mutation_visibility (or no mutations)",
         param="spatial.visibility"),
    Knob("temporal", True, "temporal reuse every frame", param="initial.temporal"),
    Knob("temporal_cap", 20.0, "H: history confidence capped at H x current", low=0.0, high=INF,
         param="temporal.cap"),
    Knob("spatial_neighbors", 4, "n per pixel and sample; cost O(n) (pairwise) or O(n^2) (balance)", low=0,
         high=MAX_NEIGHBORS, param="spatial.neighbors"),
    Knob("spatial_radius", 20.0, "r [px]", low=0.0, high=1e5, param="spatial.radius"),
    # host-side: the DI integrator launches the spatial pass this many times, ping-pong
    # (clrestir/integrators/di.py); each launch fills SpatialParams.round itself.
    Knob("spatial_rounds", 1, "spatial reuse passes per frame, each reading the previous one's output; cost ~ "
         "rounds x the spatial pass", low=1, high=MAX_SPATIAL_ROUNDS),
    Knob("mis", "pairwise", "resampling MIS weights: constant (BIASED at edges) | balance (O(n^2)) | pairwise | "
         "defensive-pairwise", choices=MIS_MODES, param=("temporal.mis", "spatial.mis")),
    Knob("mutations", 1, "k Metropolis-Hastings steps per reservoir sample per frame", low=0, high=MAX_MUTATIONS,
         note=" per frame", param="mutation.steps"),
    Knob("mutation_step", 0.05, "fixed random-walk scale: in the emitter's (u, v) square (di), in primary sample "
         "space (pt)", low=0.0, high=1.0, param="mutation.step"),
    Knob("mutation_adaptive_step", 0.5, "adaptive random-walk scale (di): the angular step in units of the BSDF "
         "lobe's width", low=0.0, high=16.0, param="mutation.adaptive_step"),
    Knob("mutation_step_mode", "adaptive", "random-walk scale: fixed (mutation_step) | adaptive "
         "(mutation_adaptive_step times the lobe width over the emitter's angular size; di only)",
         choices=STEP_MODES, param="mutation.step_mode", integrator_defaults={"pt": "fixed"}),
    Knob("mutation_independent_prob", 0.9, "probability of an independence move (a fresh sample from the light / "
         "path sampler)", low=0.0, high=1.0, param="mutation.independent_prob", integrator_defaults={"pt": 0.1}),
    Knob("mutation_hop_prob", 0.0, "probability of a triangle hop (experiments; needs the area Jacobian)",
         low=0.0, high=1.0, param="mutation.hop_prob"),
    Knob("mutation_visibility", True, "include visibility in the mutation target (a shadow ray per step); needed "
         "for unbiased mutations of visibility-aware reservoirs (temporal/spatial_visibility)",
         param="mutation.visibility"),
    Knob("mutation_kernel", "gaussian", "random-walk step: gaussian | exponential (Kelemen-style)", choices=STEP_KERNELS,
         param="mutation.step_kernel"),
    Knob("mutation_placement", "after-temporal", "where the mutation pass runs: after-temporal | before-temporal | "
         "after-spatial | on-read (a chain per borrowed copy, inside spatial reuse) | on-read-receiver (BIASED with "
         "temporal/spatial visibility) | on-read-all",
         choices=MUTATION_PLACEMENTS, param="mutation.read_target", to_param=_read_target),
    Knob("samples_per_pixel", 1, "R reservoir samples per pixel, each reused on its own", low=1,
         param="params.samples_per_pixel"),
    Knob("normal_threshold", 0.5, "reuse needs dot(n_q, n_r) >= this", low=-1.0, high=1.0,
         param=("temporal.normal_threshold", "spatial.normal_threshold")),
    Knob("depth_threshold", 0.1, "reuse needs |d_q - d_r| <= this * d_q", low=0.0, high=INF,
         param=("temporal.depth_threshold", "spatial.depth_threshold")),
    Knob("light_sampler", "power", "which light the light candidates, the mutation's independence move and the DI "
         "reference draw: power (alias table over emitted power) | bvh (light-bounds BVH: pmf by distance and "
         "orientation at the shading point; costs ~log2(lights) bound evaluations per sample); DI only",
         choices=LIGHT_SAMPLERS, param="params.light_sampler"),
    Knob("pixel_filter", "box", "box (mean over the pixel's area: jittered primary rays) | centre (one ray "
         "through the pixel centre)", choices=PIXEL_FILTERS, param="params.pixel_filter"),
    Knob("pixel_jitter", "frame", "box filter's sub-pixel offsets: frame (a new Halton point each frame, rotated "
         "per pixel: a pixel's frames stratified over its area) | fixed (frame 0's offsets in every frame: one "
         "uniform offset per pixel and seed, each frame still unbiased for the box integral, and temporal reuse "
         "of a static camera shifts between identical primary hits); host-side, centre ignores it",
         choices=PIXEL_JITTERS),
    Knob("max_depth", 3, "path integrators (pt, reference --integrator path): longest path, in segments from the "
         "eye (Mitsuba's max_depth: 1 emitters seen, 2 direct light, 3 one indirect bounce, ...); cost ~ max_depth "
         "rays per sample; pt allows up to " + str(CONSTANTS["CLR_PT_MAX_DEPTH"]) + "; DI ignores it", low=1,
         high=64, param=("path.max_depth", "pt_params.max_depth")),
    Knob("indirect_only", False, "path integrators: leave out paths of 1 and 2 segments (emitters seen, direct light)",
         param=("path.indirect_only", "pt_params.min_depth"), to_param={"pt_params.min_depth": _min_depth}),
    Knob("device", None, "OpenCL device spec (see clrestir.device)"),
)

BY_NAME = {k.name: k for k in KNOBS}


def _check_targets() -> None:
    """Every row's fields exist, and no field is filled by two rows (a merge that kept a
    row of the one flat struct fails here, at import, naming the row)."""
    seen = {}
    for k in KNOBS:
        for t in k.targets:
            arg, _, name = t.partition(".")
            if arg not in PARAMS or name not in PARAMS[arg].dtype.names:
                raise ValueError(f"clrestir/knobs.py: knob {k.name}: no parameter field {t!r} in clrestir/layout.py "
                                 f"PARAMS (use 'argument.field', argument one of {', '.join(PARAMS)})")
            if t in seen:
                raise ValueError(f"clrestir/knobs.py: knobs {seen[t]} and {k.name} both fill {t}")
            seen[t] = k.name


_check_targets()


def _limit_error(k: Knob, value) -> str | None:
    """The one-line message for a value outside knob ``k``'s type or limits, else None."""
    d = k.default
    shown = k.option
    if k.choices is not None:
        if value not in k.choices:
            return f"{shown}: unknown {value!r}; choose one of {', '.join(k.choices)}"
        return None
    if isinstance(d, bool):
        return None if isinstance(value, bool) or value in (0, 1) else f"{shown}: must be true or false, got {value!r}"
    if isinstance(d, int):
        if not isinstance(value, int) or isinstance(value, bool) or (k.low is not None and value < k.low):
            return f"{shown}: must be an integer >= {k.low}, got {value!r}"
        if k.high is not None and value > k.high:
            return f"{shown}: at most {k.high}{k.note}, got {value!r}"
        return None
    if isinstance(d, float):
        try:
            fv = float(value)
        except (TypeError, ValueError):
            return f"{shown}: must be a number, got {value!r}"
        if not (k.low <= fv <= k.high):
            return f"{shown}: must be in [{k.low}, {k.high}], got {value!r}"
    return None


def validate(values: dict) -> None:
    """Raise ClrestirError naming the knob for the first value out of range; then the
    checks that involve two knobs."""
    from .errors import ClrestirError

    res = values["resolution"]
    try:
        w, h = res
    except (TypeError, ValueError):
        raise ClrestirError(f"resolution: must be (width, height), got {res!r}") from None
    if not (isinstance(w, int) and isinstance(h, int) and w >= 1 and h >= 1):
        raise ClrestirError(f"resolution: must be WxH with positive integers, got {res!r}")
    for k in KNOBS:
        msg = _limit_error(k, values[k.name])
        if msg:
            raise ClrestirError(msg)
    if values["initial_light_candidates"] + values["initial_bsdf_candidates"] < 1:
        raise ClrestirError("initial-light-candidates + initial-bsdf-candidates must be >= 1")
    if values["mutation_independent_prob"] + values["mutation_hop_prob"] > 1.0:
        raise ClrestirError("mutation-independent-prob + mutation-hop-prob must be <= 1")
    if values["disocclusion_light_candidates"] and values["integrator"] != "di":
        raise ClrestirError(f"disocclusion-light-candidates is implemented for --integrator di only; use 0 with "
                            f"{values['integrator']}")
    if values["light_sampler"] != "power" and values["integrator"] != "di":
        raise ClrestirError(f"light-sampler: {values['light_sampler']} is implemented for --integrator di only; "
                            f"use light-sampler power with {values['integrator']}")


def param_values(settings, features) -> dict:
    """The parameter fields filled from knobs: {"argument.field": device value}, for a
    scene built with ``features`` (its ``CLR_*`` defines)."""
    return {t: k.device_value(getattr(settings, k.name), features, t) for k in KNOBS for t in k.targets}


def bias_status(settings) -> str | None:
    """None when the knobs give an unbiased estimate of every pixel's direct light,
    else the reason in one line. The rule (kernels/restir/di/gris.h): MIS weights must
    describe each input's support. Without visibility anywhere all supports are
    supp p-hat and the targets need no V. A shadow ray that removes occluded samples
    (visibility_reuse, candidate_visibility, temporal_visibility, spatial_visibility) shrinks the support of
    what it outputs to supp p-hat V, so every combine that later reads such a reservoir
    (the spatial pass, the next frame's temporal pass) must use p-hat V in its
    weights, and a mutation chain must target p-hat V (a chain on p-hat alone moves
    samples out of the support). Constant MIS is biased wherever supports differ.
    Conservative: a combination it calls biased may be unbiased by accident of order
    (e.g. mutations that only ever see unrestricted reservoirs)."""
    s = settings
    if s.mis == "constant" and (s.temporal or s.spatial_neighbors > 0):
        return "constant MIS weights (biased at shadow and geometric edges)"
    spatial = s.spatial_neighbors > 0
    # candidate_visibility restricts the initial reservoir to supp p-hat V exactly as
    # visibility_reuse does (initial.cl), so it obeys the same rule
    initial_vis = s.visibility_reuse or s.candidate_visibility
    vis_any = initial_vis or s.temporal_visibility or s.spatial_visibility
    if not vis_any:
        return None
    if s.temporal and not s.temporal_visibility and (spatial and s.spatial_visibility or initial_vis):
        return "temporal reuse without temporal_visibility reads visibility-restricted reservoirs"
    if spatial and not s.spatial_visibility and (s.temporal and s.temporal_visibility or initial_vis):
        return "spatial reuse without spatial_visibility reads visibility-restricted reservoirs"
    if s.mutations > 0 and not s.mutation_visibility:
        return "mutations without mutation_visibility move samples out of a visibility-restricted support"
    if s.mutations > 0 and s.mutation_placement == "on-read-receiver":
        # its chain targets p-hat_q V_q 1[p-hat_i > 0]; input i's support is supp p-hat_i V_i
        return "the on-read-receiver chain restricts to p-hat_i > 0, not to p-hat_i V_i > 0"
    return None
