"""What every integrator offers, and what a frame returns.

Two levels. ``Integrator`` is what the instruments (``clrestir.covariance``,
``clrestir.sweep``), the CLI and the tests drive: ``clrestir.pipeline.Renderer``, which
renders a frame sequence of one scene (``clrestir.scene_data.SceneData`` on one device)
with one set of ``RenderSettings``. ``FrameIntegrator`` is what the renderer dispatches
its frames to, the class that ``settings.integrator`` names in
``clrestir.integrators.INTEGRATORS``: ReSTIR DI (``integrators/di.py``) first; a
path-reuse integrator (ReSTIR PT) takes the same shape and owns its own per-frame
buffers and passes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class FrameResult:
    """One rendered frame: linear RGB (H, W, 3), per-stage ms from profiling events,
    host wall-clock ms, the device anomaly counts, the mutation acceptance rate
    (None without mutations) and, from a renderer built with ``count_rays``, the
    frame's traversal queries by kind (``layout.RAY_COUNTERS``; None otherwise)."""

    image: np.ndarray
    frame: int
    stage_ms: dict = field(default_factory=dict)
    wall_ms: float = 0.0
    errors: dict = field(default_factory=dict)
    acceptance_rate: float | None = None
    rays: dict | None = None


@runtime_checkable
class Integrator(Protocol):
    """The interface of an integrator over a frame sequence.

    ``render_frame`` renders the next frame and returns its estimate (what it
    estimates, in which measure, is each integrator's docstring); ``render`` restarts
    the sequence and renders ``frames`` of it; ``reset`` drops the temporal history;
    ``set_settings`` changes runtime knobs without rebuilding kernels; ``reference``
    returns an independent estimate of the same quantity without reuse, as per-pixel
    mean and standard error (H, W, 3); ``aovs`` the primary-hit AOVs of a frame.
    """

    settings: object
    frame: int

    def render_frame(self) -> FrameResult: ...

    def render(self, frames: int | None = None, on_frame=None) -> FrameResult: ...

    def reset(self) -> None: ...

    def set_settings(self, settings) -> None: ...

    def reference(self, spp: int, seed: int = 0, frame: int = 0, batch: int = 64, on_batch=None): ...

    def aovs(self, frame: int = 0) -> dict: ...


@runtime_checkable
class FrameIntegrator(Protocol):
    """One integrator's frame sequence over a renderer ``host`` (its scene, program,
    parameter structs, launcher, G-buffer ring and error counters). What an integrator
    uses of the host: ``settings``, ``device``, ``width``, ``height``, ``pixels``,
    ``surfaces`` (the G-buffer ring of two), ``_start_frame(frame, overrides)`` and
    ``_finish_frame(...)`` (a frame's bookkeeping), ``_write_params(frame, overrides)`` (every
    parameter struct of a frame, from the knob table), ``_run(pass, n, **buffers)``
    (launch a declared pass, buffers by name), ``_gbuffer(surfaces)``,
    ``_clear_errors()`` and ``_read_errors()``.

    ``PASSES`` are the declared passes (clrestir.passes) it launches, built with the
    host's G-buffer and reference passes; ``alloc`` (re)allocates its per-pixel buffers
    for the host's resolution; ``render_frame`` renders frame ``frame`` and advances it.
    """

    PASSES: tuple
    frame: int

    def alloc(self) -> None: ...

    def render_frame(self) -> FrameResult: ...
