"""The ReSTIR PT mutation stage (kernels/passes/pt/mutate.cl, kernels/restir/pt/mutation.h):
k = ``mutations`` Metropolis-Hastings steps per path reservoir between temporal and
spatial reuse (``mutation_placement = "after-temporal"``), with the DI knobs
``mutation_step``, ``mutation_kernel`` and ``mutation_independent_prob`` (one name in the
CLI, the API and the scene file). The target of a path sample already contains its
visibility, so ``mutation_visibility`` does not apply; the placements before-temporal,
after-spatial and on-read-receiver, the triangle hop and the adaptive scale are DI-only
(on-read and on-read-all: integrators/pt.py, kernels/restir/pt/reuse.h).
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from .. import layout, passes
from ..errors import ClrestirError

MF = cl.mem_flags
#: The placements ReSTIR PT runs: this pass (after-temporal), or chains inside spatial
#: reuse on every borrowed path (on-read; on-read-all: the canonical too), kernels/restir/pt/reuse.h.
PT_PLACEMENTS = ("after-temporal", "on-read", "on-read-all")


def check(settings) -> None:
    """One-line errors for the mutation knobs the pt integrator does not support."""
    s = settings
    if s.mutations == 0:
        return
    if s.mutation_placement not in PT_PLACEMENTS:
        raise ClrestirError(f"mutation-placement: {s.mutation_placement} is not supported for pt "
                            f"({', '.join(PT_PLACEMENTS)} are)")
    if s.mutation_hop_prob > 0.0:
        raise ClrestirError("mutation-hop-prob: the triangle hop is not supported for pt (set it to 0)")
    if s.mutation_step_mode != "fixed":
        raise ClrestirError(f"mutation-step-mode: {s.mutation_step_mode} is not supported for pt (fixed is)")


def mutate(pt, surfaces, reservoirs) -> cl.Event:
    """Run the mutation pass of ReSTIR PT ``pt`` (a ``ReSTIRPT``) in place on ``reservoirs``
    for the frame whose primary hits are ``surfaces``; counts go to ``pt.mutation_stats``."""
    h = pt.host
    check(h.settings)
    if getattr(pt, "mutation_stats", None) is None:
        pt.mutation_stats = cl.Buffer(h.device.context, MF.READ_WRITE, layout.MUTATION_STATS.dtype.itemsize)
    cl.enqueue_fill_buffer(h.device.queue, pt.mutation_stats, np.uint32(0), 0, layout.MUTATION_STATS.dtype.itemsize)
    return h._run(passes.PT_MUTATE, h.pixels, surfaces=surfaces, reservoirs=reservoirs, stats=pt.mutation_stats)


def acceptance_rate(pt, events: dict) -> float | None:
    """Accepted / proposed Metropolis-Hastings steps of this frame's mutation pass (None
    without one, or without proposals)."""
    if "mutation" not in events:
        return None
    st = layout.MUTATION_STATS.zeros(1)
    cl.enqueue_copy(pt.host.device.queue, st, pt.mutation_stats)
    props, accs = layout.mutation_counts(st)
    return accs / props if props else None
