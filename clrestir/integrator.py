"""What every integrator offers, and what a frame returns.

ReSTIR DI (``clrestir.pipeline.Renderer``) is the first integrator; a path-reuse
integrator (ReSTIR PT) takes the same shape, so the instruments (``clrestir.covariance``,
``clrestir.sweep``), the CLI and the tests drive either through this interface. Every
integrator renders a frame sequence of one scene (``clrestir.scene_data.SceneData`` on
one device) with one set of ``RenderSettings`` and owns its per-frame buffers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class FrameResult:
    """One rendered frame: linear RGB (H, W, 3), per-stage ms from profiling events,
    host wall-clock ms, the device anomaly counts, and the mutation acceptance rate
    (None without mutations)."""

    image: np.ndarray
    frame: int
    stage_ms: dict = field(default_factory=dict)
    wall_ms: float = 0.0
    errors: dict = field(default_factory=dict)
    acceptance_rate: float | None = None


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
