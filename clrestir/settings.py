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


class _IntegratorDefault:
    """Field default of a knob whose default depends on the integrator
    (``Knob.integrator_defaults``): replaced in __post_init__ by the default for the
    settings' own ``integrator``."""

    def __repr__(self):
        return "<the integrator's default>"


INTEGRATOR_DEFAULT = _IntegratorDefault()
_BY_INTEGRATOR = tuple(k for k in knobs.KNOBS if k.integrator_defaults)


def _post_init(self) -> None:
    # Which fields took their integrator's default: replace() re-resolves those when
    # it changes the integrator (RenderSettings(integrator="pt") and
    # RenderSettings().replace(integrator="pt") are the same settings).
    unset = set()
    for k in _BY_INTEGRATOR:
        if getattr(self, k.name) is INTEGRATOR_DEFAULT:
            setattr(self, k.name, k.default_for(self.integrator))
            unset.add(k.name)
    self._integrator_defaulted = frozenset(unset)


def _replace(self, **changes) -> "RenderSettings":
    keep = {n: INTEGRATOR_DEFAULT for n in getattr(self, "_integrator_defaulted", ()) if n not in changes}
    return dataclasses.replace(self, **keep, **changes)


def _field(k):
    default = INTEGRATOR_DEFAULT if k.integrator_defaults else k.default
    return (k.name, object if k.default is None else type(k.default), field(default=default, metadata={"help": k.help}))


RenderSettings = dataclasses.make_dataclass(
    "RenderSettings",
    [_field(k) for k in knobs.KNOBS],
    namespace={"validate": _validate, "replace": _replace, "__post_init__": _post_init, "__module__": __name__},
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
