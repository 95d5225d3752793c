"""Render settings: every runtime knob, with the same name in the API, the scene
file's ``[render]`` table and the CLI (``initial_light_candidates`` <->
``--initial-light-candidates``). Changing any of them never rebuilds a kernel.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from .errors import ClrestirError
from .layout import MIS_MODES

#: on-read: inside spatial reuse every borrowed copy gets the receiver's own chain,
#: targeting the neighbour's p-hat; on-read-receiver: the same, targeting the
#: receiver's p-hat (kernels/restir/mutation.h, "On-read mutation"); on-read-all: as
#: on-read, and the pixel's own (canonical) sample gets a chain too.
MUTATION_PLACEMENTS = ("after-temporal", "before-temporal", "after-spatial", "on-read", "on-read-receiver",
                       "on-read-all")
STEP_KERNELS = ("gaussian", "exponential")
#: k per reservoir sample and frame; 2^20 steps (a frame of hours at 512^2) keeps the
#: mutation pass's per-work-group sums of 64 items within 32 bits.
MAX_MUTATIONS = 1 << 20


def _knob(default, help: str):
    """A settings field whose help text (meaning, unit, cost) the CLI shows."""
    return field(default=default, metadata={"help": help})


@dataclass
class RenderSettings:
    """Knobs of the ReSTIR DI pipeline; each field's ``help`` gives its meaning, unit and cost
    (the CLI shows it)."""

    resolution: tuple = _knob((512, 512), "(width, height) [px]")
    frames: int = _knob(8, "frames in the sequence; the last is the result")
    seed: int = _knob(0, "user seed, hashed with pixel, frame, pass and dimension")
    initial_light_candidates: int = _knob(8, "N_L per pixel and sample; cost ~ N_L target evaluations")
    initial_bsdf_candidates: int = _knob(1, "N_B per pixel and sample; cost ~ N_B rays (emitter BVH)")
    visibility_reuse: bool = _knob(False, "one shadow ray on the initial pick")
    temporal: bool = _knob(True, "temporal reuse every frame")
    temporal_cap: float = _knob(20.0, "H: history confidence capped at H x current")
    spatial_neighbors: int = _knob(4, "n per pixel and sample; cost O(n) (pairwise) or O(n^2) (balance)")
    spatial_radius: float = _knob(20.0, "r [px]")
    mis: str = _knob("pairwise", "constant | balance | pairwise | defensive-pairwise")
    mutations: int = _knob(1, "k Metropolis-Hastings steps per reservoir sample per frame")
    mutation_step: float = _knob(0.05, "random-walk scale in the emitter's (u, v) square")
    mutation_independent_prob: float = _knob(0.1, "probability of an independence move")
    mutation_hop_prob: float = _knob(0.0, "probability of a triangle hop (experiments; needs the area Jacobian)")
    mutation_visibility: bool = _knob(False, "include visibility in the mutation target (a shadow ray per step)")
    mutation_kernel: str = _knob("gaussian", "gaussian | exponential (Kelemen-style)")
    mutation_placement: str = _knob("after-temporal", "after-temporal | before-temporal | after-spatial | on-read "
                                    "(every borrowed copy, neighbour's p-hat) | on-read-receiver | on-read-all")
    samples_per_pixel: int = _knob(1, "R reservoir samples per pixel, each reused on its own")
    normal_threshold: float = _knob(0.5, "reuse needs dot(n_q, n_r) >= this")
    depth_threshold: float = _knob(0.1, "reuse needs |d_q - d_r| <= this * d_q")
    device: str | None = _knob(None, "OpenCL device spec (see clrestir.device)")

    def validate(self) -> "RenderSettings":
        """Raise ClrestirError naming the knob for any value out of range."""
        try:
            w, h = self.resolution
        except (TypeError, ValueError):
            raise ClrestirError(f"resolution: must be (width, height), got {self.resolution!r}") from None
        ints = {
            "frames": (self.frames, 1),
            "initial_light_candidates": (self.initial_light_candidates, 0),
            "initial_bsdf_candidates": (self.initial_bsdf_candidates, 0),
            "spatial_neighbors": (self.spatial_neighbors, 0),
            "mutations": (self.mutations, 0),
            "samples_per_pixel": (self.samples_per_pixel, 1),
            "seed": (self.seed, 0),
        }
        for name, (v, lo) in ints.items():
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                raise ClrestirError(f"{name.replace('_', '-')}: must be an integer >= {lo}, got {v!r}")
        if not (isinstance(w, int) and isinstance(h, int) and w >= 1 and h >= 1):
            raise ClrestirError(f"resolution: must be WxH with positive integers, got {self.resolution!r}")
        if self.initial_light_candidates + self.initial_bsdf_candidates < 1:
            raise ClrestirError("initial-light-candidates + initial-bsdf-candidates must be >= 1")
        if self.mutation_independent_prob + self.mutation_hop_prob > 1.0:
            raise ClrestirError("mutation-independent-prob + mutation-hop-prob must be <= 1")
        if self.mutations > MAX_MUTATIONS:
            # the mutation pass sums a work-group's counts in 32 bits (64 items)
            raise ClrestirError(f"mutations: at most {MAX_MUTATIONS} per frame, got {self.mutations}")
        if self.spatial_neighbors > 16:
            raise ClrestirError(f"spatial-neighbors: at most 16, got {self.spatial_neighbors}")
        if self.mis not in MIS_MODES:
            raise ClrestirError(f"mis: unknown mode {self.mis!r}; choose one of {', '.join(MIS_MODES)}")
        if self.mutation_kernel not in STEP_KERNELS:
            raise ClrestirError(f"mutation-kernel: unknown {self.mutation_kernel!r}; choose {', '.join(STEP_KERNELS)}")
        if self.mutation_placement not in MUTATION_PLACEMENTS:
            raise ClrestirError(
                f"mutation-placement: unknown {self.mutation_placement!r}; choose {', '.join(MUTATION_PLACEMENTS)}"
            )
        floats = {
            "temporal_cap": (self.temporal_cap, 0.0, float("inf")),
            "spatial_radius": (self.spatial_radius, 0.0, 1e5),
            "mutation_step": (self.mutation_step, 0.0, 1.0),
            "mutation_independent_prob": (self.mutation_independent_prob, 0.0, 1.0),
            "mutation_hop_prob": (self.mutation_hop_prob, 0.0, 1.0),
            "normal_threshold": (self.normal_threshold, -1.0, 1.0),
            "depth_threshold": (self.depth_threshold, 0.0, float("inf")),
        }
        for name, (v, lo, hi) in floats.items():
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ClrestirError(f"{name.replace('_', '-')}: must be a number, got {v!r}") from None
            if not (lo <= fv <= hi):
                raise ClrestirError(f"{name.replace('_', '-')}: must be in [{lo}, {hi}], got {v!r}")
        return self

    def replace(self, **changes) -> "RenderSettings":
        return dataclasses.replace(self, **changes)


KNOBS = tuple(f.name for f in dataclasses.fields(RenderSettings) if f.name != "device")


def settings_from_dict(values: dict, where: str = "settings") -> RenderSettings:
    """Settings from a mapping with knob names (underscores or dashes); unknown keys are errors."""
    out = {}
    for k, v in values.items():
        key = k.replace("-", "_")
        if key not in KNOBS:
            raise ClrestirError(f"{where}: {k}: unknown render setting")
        if key == "resolution":
            v = tuple(v)
        out[key] = v
    return RenderSettings(**out).validate()
