"""The path reference: a unidirectional path tracer with next-event estimation and
balance-heuristic MIS at every vertex (kernels/passes/path/reference.cl), no reuse.

It is the ground truth for path reuse: per pixel, the mean and standard error of
independent samples of the radiance carried by paths of 1 .. ``max_depth`` segments
(Mitsuba's ``max_depth`` convention: 1 = emitters seen directly, 2 = direct light,
3 = one indirect bounce, ...), filtered by ``settings.pixel_filter`` as the DI reference
(``clrestir.pipeline.Renderer.reference``) is: ``box`` averages over the pixel's area,
``centre`` takes the pixel centre. ``indirect_only`` leaves out the paths of 1 and 2
segments, ``hide_emitters`` those of 1 segment. The kernel's comment states the
integral in the product area measure and the MIS weights.
"""

from __future__ import annotations

from .. import passes
from ..device import Device
from ..errors import ClrestirError
from ..pipeline import PassHost
from ..scene.model import Scene
from ..scene_data import SceneData
from ..settings import RenderSettings
from .reference import sample_batches


class PathReference(PassHost):
    """Path-traced reference images of one scene on one device.

    ``settings`` supplies the resolution, ``pixel_filter``, ``max_depth`` and
    ``indirect_only`` (the ReSTIR knobs are unused). ``data``: the scene already on the
    device (a ``Renderer``'s ``data`` for the same scene and ``recentre``), else uploaded
    here. Its one pass is launched, and its parameters (FrameParams and PathParams, from
    the knob table) filled, as every integrator's are (``clrestir.pipeline.PassHost``).
    ``error_totals`` sums the device anomaly counters over every launch; ``test_flags``
    (CLR_TEST_PATH_* bits) selects deliberately wrong kernel variants, for
    negative-control tests only.
    """

    def __init__(self, scene: Scene, settings: RenderSettings | None = None, device: Device | None = None,
                 data: SceneData | None = None, recentre: bool = True):
        # Render space as clrestir.pipeline.Renderer's (a scene far from the origin moved
        # near it, exactly: pipeline.render_origin), so that ``data`` may be a Renderer's
        # SceneData of the same scene and both see the same bits.
        super().__init__(scene, settings, device, data=data, recentre=recentre)
        self._build_passes(passes.PATH_PASSES)

    def set_settings(self, settings: RenderSettings) -> None:
        """Change knobs (resolution, pixel filter, depth, ...); never rebuilds the kernel."""
        self.settings = settings.validate()
        self._set_size()

    def reference(self, spp: int, seed: int = 0, frame: int = 0, batch: int = 64, on_batch=None,
                  hide_emitters: bool = False, rr_depth: int = 0):
        """Per-pixel mean and standard error (H, W, 3), float64, of ``spp`` independent
        path samples with the camera of ``frame``. ``rr_depth`` > 0 turns on Russian
        roulette from the vertex at that many segments from the eye (unbiased, noisier
        per sample; 0, the default, traces every path to ``max_depth``)."""
        if spp < 1:
            raise ClrestirError(f"spp: must be >= 1, got {spp}")
        if self.settings.light_sampler != "power":
            raise ClrestirError("light-sampler: bvh is implemented for the DI reference only; the path reference "
                                "needs light-sampler power")
        if rr_depth < 0:
            raise ClrestirError(f"rr-depth: must be >= 0, got {rr_depth}")
        self._clear_errors()
        return sample_batches(self, passes.PATH_REFERENCE, spp, seed, frame, batch, on_batch,
                              lambda n: {"path.spp": n, "path.hide_emitters": int(hide_emitters),
                                         "path.rr_depth": rr_depth})
