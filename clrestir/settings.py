"""Render settings: every runtime knob, with the same name in the API, the scene
file's ``[render]`` table and the CLI (``initial_light_candidates`` <->
``--initial-light-candidates``). Changing any of them never rebuilds a kernel. The
knobs themselves (defaults, limits, help, the kernel field each fills) are declared
once, in ``clrestir.knobs``; this module makes the settings class from them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import field

from . import knobs
from .errors import ClrestirError
from .knobs import MAX_MUTATIONS, MUTATION_PLACEMENTS, PIXEL_FILTERS, STEP_KERNELS  # noqa: F401  (re-exported)


def _validate(self) -> "RenderSettings":
    """Raise ClrestirError naming the knob for any value out of range (the limits of
    ``clrestir.knobs.KNOBS``); returns self."""
    knobs.validate(dataclasses.asdict(self))
    return self


def _replace(self, **changes) -> "RenderSettings":
    return dataclasses.replace(self, **changes)


RenderSettings = dataclasses.make_dataclass(
    "RenderSettings",
    [(k.name, object if k.default is None else type(k.default), field(default=k.default, metadata={"help": k.help}))
     for k in knobs.KNOBS],
    namespace={"validate": _validate, "replace": _replace, "__module__": __name__},
)
RenderSettings.__doc__ = """Knobs of the ReSTIR DI pipeline, one field per row of ``clrestir.knobs.KNOBS``
(default, limits, and the meaning, unit and cost in each field's ``help``, which the CLI
shows). ``validate()`` checks them; ``replace(**changes)`` copies with changes."""

KNOBS = tuple(k.name for k in knobs.KNOBS if k.name != "device")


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
