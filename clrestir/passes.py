"""Declared passes: each pass kernel's file, name and arguments by name.

A ``Pass`` names the arguments of its ``__kernel`` in order and which of them the
kernel writes. When a program is built, ``Pass.signature`` checks the declaration
against the kernel's own argument names and ``const`` qualifiers (OpenCL's kernel
argument info, which ``clrestir.program`` builds every program with), so a reordered
or renamed kernel parameter fails at build time with a message naming the file and the
pass, instead of running with the wrong buffers. ``Pass.arguments`` then binds buffers
by name: a launch names its buffers, never their positions.

Each pass kernel takes the frame's parameters (``params``, ``layout.FRAME_PARAMS``) and
its own stage's struct (``initial``, ``temporal``, ``spatial``, ``mutation``,
``reference``: ``layout.PARAMS``) under those names, declared like buffers; the check
also makes sure such an argument has its struct's type.

Arguments in ``optional`` exist only in some builds (texture buffers without
``CLR_TEXTURES``); a launch supplies them, and they are passed when the kernel has them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pyopencl as cl

from .errors import ClrestirError, KernelBuildError
from .layout import PARAMS

#: The arguments every pass kernel ends with, which the launcher supplies itself (after
#: its stage's parameter struct, if it has one).
COMMON = ("errors", "params")
#: The scene's texture buffers, in the order CLR_TEXTURE_ARGS declares them.
TEXTURES = ("texels", "tex_info")


@dataclass(frozen=True)
class Pass:
    """One pass kernel.

    stage : the name of its timing in ``FrameResult.stage_ms``.
    file, kernel : the kernel's file under ``kernels/`` and its ``__kernel`` name.
    args : every argument, in the kernel's order (its stage structs, then ``COMMON``, last).
    writes : the arguments the kernel writes (non-const pointers); all others are
        read-only (const) inputs.
    optional : arguments that only some builds declare.
    """

    stage: str
    file: str
    kernel: str
    args: tuple[str, ...]
    writes: frozenset = field(default_factory=frozenset)
    optional: frozenset = field(default_factory=frozenset)

    @property
    def params(self) -> tuple[str, ...]:
        """The parameter structs the pass reads (names of ``layout.PARAMS``)."""
        return tuple(a for a in self.args if a in PARAMS)

    def signature(self, kernel: cl.Kernel) -> tuple[str, ...]:
        """The kernel's argument names, checked against the declaration; raises
        KernelBuildError naming the difference."""
        n = kernel.num_args
        try:
            names = tuple(kernel.get_arg_info(i, cl.kernel_arg_info.NAME) for i in range(n))
            quals = tuple(kernel.get_arg_info(i, cl.kernel_arg_info.TYPE_QUALIFIER) for i in range(n))
            types = tuple(kernel.get_arg_info(i, cl.kernel_arg_info.TYPE_NAME) for i in range(n))
        except cl.Error as e:  # a driver without argument info: nothing to check against
            raise KernelBuildError(f"{self.file}: {self.kernel}: no kernel argument info ({e})", "") from None
        expected = tuple(a for a in self.args if a in names or a not in self.optional)
        if names != expected:
            raise KernelBuildError(
                f"{self.file}: kernel {self.kernel} takes ({', '.join(names)}) but clrestir/passes.py declares "
                f"({', '.join(expected)})", "")
        for name, q, t in zip(names, quals, types):
            if name in PARAMS and t.replace(" ", "") != PARAMS[name].name + "*":
                raise KernelBuildError(
                    f"{self.file}: {self.kernel}: '{name}' is a {t} but clrestir/layout.py PARAMS gives it "
                    f"{PARAMS[name].name}", "")
            const = bool(q & cl.kernel_arg_type_qualifier.CONST)
            if name in self.writes and const:
                raise KernelBuildError(f"{self.file}: {self.kernel}: '{name}' is declared written but is const", "")
            if name not in self.writes and not const:
                raise KernelBuildError(
                    f"{self.file}: {self.kernel}: '{name}' is not const but the pass does not declare it written", "")
        return names

    def arguments(self, names: tuple[str, ...], buffers: dict) -> list:
        """``buffers`` (name -> buffer) in the order of the kernel's ``names`` (from
        ``signature``); every declared input must be there, and nothing else."""
        unknown = set(buffers) - set(self.args)
        if unknown:
            raise ClrestirError(f"{self.kernel}: no argument named {', '.join(sorted(unknown))}")
        missing = [a for a in names if a not in buffers]
        if missing:
            raise ClrestirError(f"{self.kernel}: no buffer given for {', '.join(missing)}")
        return [buffers[a] for a in names]


# ReSTIR DI and the reference estimator (kernels/passes/). The scene buffers are the
# names of SceneData.buffers; the rest are the per-frame buffers of Renderer.
GBUFFER = Pass("gbuffer", "passes/gbuffer.cl", "gbuffer",
               ("nodes", "blocks", "tris", "shading", "materials", *TEXTURES, "surfaces", *COMMON),
               writes=frozenset({"surfaces", "errors"}), optional=frozenset(TEXTURES))
INITIAL = Pass("initial", "passes/di/initial.cl", "initial_candidates",
               ("nodes", "blocks", "light_nodes", "light_blocks", "light_tri_light", "lights", "alias", "light_tree",
                "surfaces", "prev_surfaces", "reservoirs", "initial", "temporal", *COMMON),
               writes=frozenset({"reservoirs", "errors"}))
TEMPORAL = Pass("temporal", "passes/di/temporal.cl", "temporal_reuse",
                ("lights", "alias", "surfaces", "prev_surfaces", "prev_reservoirs", "reservoirs", "temporal", *COMMON),
                writes=frozenset({"reservoirs", "errors"}))
# Temporal reuse with visibility in its targets (temporal_visibility): the same file,
# a second kernel that also reads the BVH.
TEMPORAL_VISIBLE = Pass("temporal", "passes/di/temporal.cl", "temporal_reuse_visible",
                        ("nodes", "blocks", "lights", "alias", "surfaces", "prev_surfaces", "prev_reservoirs",
                         "reservoirs", "temporal", *COMMON),
                        writes=frozenset({"reservoirs", "errors"}))
MUTATE = Pass("mutation", "passes/di/mutate.cl", "mutate",
              ("nodes", "blocks", "lights", "alias", "light_tree", "surfaces", "reservoirs", "stats", "mutation",
               *COMMON),
              writes=frozenset({"reservoirs", "stats", "errors"}))
SPATIAL = Pass("spatial", "passes/di/spatial.cl", "spatial_reuse",
               ("lights", "alias", "surfaces", "reservoirs", "out", "spatial", *COMMON),
               writes=frozenset({"out", "errors"}))
# Spatial reuse with on-read mutation (mutation_placement on-read*): the same file, a
# second kernel, so that SPATIAL stays the same code.
SPATIAL_MUTATE = Pass("spatial", "passes/di/spatial.cl", "spatial_reuse_mutate",
                      ("nodes", "blocks", "lights", "alias", "light_tree", "surfaces", "reservoirs", "out", "stats",
                       "spatial",
                       "mutation", *COMMON),
                      writes=frozenset({"out", "stats", "errors"}))
# Spatial reuse with visibility in its targets (spatial_visibility), without on-read
# mutation (SPATIAL_MUTATE reads spatial_visibility itself).
SPATIAL_VISIBLE = Pass("spatial", "passes/di/spatial.cl", "spatial_reuse_visible",
                       ("nodes", "blocks", "lights", "alias", "surfaces", "reservoirs", "out", "spatial", *COMMON),
                       writes=frozenset({"out", "errors"}))
SHADE = Pass("shade", "passes/di/shade.cl", "shade",
             ("nodes", "blocks", "lights", "alias", "surfaces", "reservoirs", "image", *COMMON),
             writes=frozenset({"image", "errors"}))
# The reference writes `surfaces` with the box filter: each sample's own primary hit.
REFERENCE = Pass("reference", "passes/reference.cl", "reference",
                 ("nodes", "blocks", "tris", "shading", "materials", *TEXTURES, "lights", "alias", "light_tree",
                  "surfaces", "sum", "sum_sq", "reference", *COMMON),
                 writes=frozenset({"surfaces", "sum", "sum_sq", "errors"}), optional=frozenset(TEXTURES))

DI_PASSES = (GBUFFER, INITIAL, TEMPORAL, TEMPORAL_VISIBLE, MUTATE, SPATIAL, SPATIAL_MUTATE, SPATIAL_VISIBLE, SHADE,
             REFERENCE)

# ReSTIR PT (kernels/passes/pt/, host clrestir/integrators/pt.py). Its kernels read the
# frame and the reuse knobs as DI's do (`params`, `temporal`, `spatial`), and their own
# knobs from PtParams, `pt_params`.
PT_SCENE = ("nodes", "blocks", "tris", "shading", "materials", *TEXTURES, "lights", "alias")
PT_INITIAL = Pass("initial", "passes/pt/initial.cl", "pt_initial",
                  (*PT_SCENE, "surfaces", "reservoirs", "pt_params", *COMMON),
                  writes=frozenset({"reservoirs", "errors"}), optional=frozenset(TEXTURES))
PT_TEMPORAL = Pass("temporal", "passes/pt/temporal.cl", "pt_temporal",
                   (*PT_SCENE, "surfaces", "prev_surfaces", "prev_reservoirs", "reservoirs", "temporal", "pt_params",
                    *COMMON),
                   writes=frozenset({"reservoirs", "errors"}), optional=frozenset(TEXTURES))
PT_SPATIAL = Pass("spatial", "passes/pt/spatial.cl", "pt_spatial",
                  (*PT_SCENE, "surfaces", "reservoirs", "out", "spatial", "pt_params", *COMMON),
                  writes=frozenset({"out", "errors"}), optional=frozenset(TEXTURES))
# The path mutation pass (kernels/restir/pt/mutation.h), between temporal and spatial reuse.
PT_MUTATE = Pass("mutation", "passes/pt/mutate.cl", "pt_mutate",
                 (*PT_SCENE, "surfaces", "reservoirs", "stats", "mutation", "pt_params", *COMMON),
                 writes=frozenset({"reservoirs", "stats", "errors"}), optional=frozenset(TEXTURES))
# Spatial reuse with on-read mutation of every borrowed path (mutation_placement on-read,
# on-read-all; kernels/restir/pt/reuse.h): the same file, a second kernel, so that
# PT_SPATIAL stays the same code.
PT_SPATIAL_MUTATE = Pass("spatial", "passes/pt/spatial.cl", "pt_spatial_mutate",
                         (*PT_SCENE, "surfaces", "reservoirs", "out", "stats", "spatial", "mutation", "pt_params",
                          *COMMON),
                         writes=frozenset({"out", "stats", "errors"}), optional=frozenset(TEXTURES))
PT_SHADE = Pass("shade", "passes/pt/shade.cl", "pt_shade",
                ("surfaces", "reservoirs", "image", "pt_params", *COMMON),
                writes=frozenset({"image", "errors"}))
PT_PASSES = (PT_INITIAL, PT_TEMPORAL, PT_MUTATE, PT_SPATIAL, PT_SPATIAL_MUTATE, PT_SHADE)

# The path reference (kernels/passes/path/): traces every sample's camera ray itself.
PATH_REFERENCE = Pass("path_reference", "passes/path/reference.cl", "path_reference",
                      ("nodes", "blocks", "tris", "shading", "materials", *TEXTURES, "lights", "alias", "sum", "sum_sq",
                       "path", *COMMON),
                      writes=frozenset({"sum", "sum_sq", "errors"}), optional=frozenset(TEXTURES))
PATH_PASSES = (PATH_REFERENCE,)
