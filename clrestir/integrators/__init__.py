"""The integrators, one module each, over the scene on the device that
``clrestir.pipeline.Renderer`` holds (its built program, parameter buffers, launcher,
G-buffers and error counters).

    di.py         ReSTIR DI with MCMC mutations: the stage launches of a frame, the
                  reservoir ring, where the mutation pass goes
    reference.py  the reference estimator (independent samples, no reuse)

``INTEGRATORS`` maps the ``integrator`` knob's values (``clrestir.knobs.INTEGRATORS``)
to the class that renders frames; ``Renderer`` makes the one its settings name. A new
integrator (a path tracer, ReSTIR PT) is a module here with the same methods as
``di.ReSTIRDI`` (``alloc``, ``render_frame``, ``frame``), its name in the knob's choices
and a row below.
"""

from __future__ import annotations

from .. import knobs
from .di import ReSTIRDI
from .reference import Reference

#: integrator knob value -> class rendering the frame sequence
INTEGRATORS = {"restir-di": ReSTIRDI}
if set(INTEGRATORS) != set(knobs.INTEGRATORS):
    raise ImportError("clrestir/integrators/__init__.py INTEGRATORS and clrestir/knobs.py INTEGRATORS must agree")

__all__ = ["INTEGRATORS", "ReSTIRDI", "Reference"]
