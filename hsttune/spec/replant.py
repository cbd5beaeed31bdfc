"""A spec put on another plant: a python-control system or a plant object of
:mod:`hsttune.model.lti` / :mod:`hsttune.model.plant` in place of the file's ``[plant]``
(``hsttune.tune(spec, plant=...)``), checked by the same rules as a parsed spec."""

from __future__ import annotations

import dataclasses
from typing import Any

from hsttune.spec.plantspec import plant_checks, plant_rules
from hsttune.spec.reader import Reader
from hsttune.spec.specfile import Spec


def with_plant(spec: Spec, plant: Any, description: str = "",
               unstable_poles: int | None = None, integrators: int | None = None) -> Spec:
    """``spec`` on another plant: a :class:`~hsttune.model.lti.LinearPlant`, a modal
    :class:`~hsttune.model.plant.Plant`, or a python-control ``TransferFunction``,
    ``StateSpace`` or ``FrequencyResponseData`` (raises :class:`SpecError`, one line).

    An FRD cannot show its open-loop RHP poles or integrators: state them
    (``unstable_poles``, ``integrators``), or they are the spec's own frd ``[plant]``'s;
    an FRD with neither is refused.  parse_spec's rules apply (:func:`plant_rules`)."""
    from hsttune.model.lti import from_control

    r = Reader(spec.path)
    stated = {"unstable_poles": unstable_poles, "integrators": integrators}
    if not hasattr(plant, "response_normalized"):
        counts = _frd_counts(r, spec, stated) if _is_frd(plant) else (0, 0)
        try:
            g = spec.grid
            plant = from_control(plant, description, (g.f_min_hz, g.f_max_hz), *counts)
        except (ValueError, TypeError) as e:
            raise r.fail("plant", f"{e} (expected a SISO continuous-time python-control "
                                  "system)") from None
    for key, v in stated.items():
        if v is not None and getattr(plant, key, v) != v:
            raise r.fail("plant", f"{key} = {v} stated, the plant has {getattr(plant, key)} "
                                  "(expected them to agree, or not stated)")
    plant_rules(r, plant, spec.requirements, spec.scenario, spec.uncertainty)
    warnings = plant_checks(r, plant, spec.blocks, spec.requirements, spec.grid,
                            spec.implementation, spec.objective)
    desc = description or getattr(plant, "description", "") or "modal plant"
    return dataclasses.replace(spec, plant=plant, plant_description=desc, warnings=warnings)


def _is_frd(sys: Any) -> bool:
    import control

    return isinstance(sys, control.FrequencyResponseData)


def _frd_counts(r: Reader, spec: Spec, stated: dict) -> tuple[int, int]:
    """(unstable_poles, integrators) of an FRD: as stated, else the spec's frd [plant]'s."""
    own = spec.plant if not getattr(spec.plant, "has_ss", True) else None
    out = []
    for key in ("unstable_poles", "integrators"):
        v = stated[key] if stated[key] is not None else getattr(own, key, None)
        if v is None:
            raise r.fail("plant", "a FrequencyResponseData cannot show its "
                                  f"{key.replace('_', ' ')} (expected tune(spec, plant=frd, "
                                  f"{key}=...) or a spec whose [plant] is frd)")
        if not (isinstance(v, int) and v >= 0):
            raise r.fail("plant", f"{key} = {v!r} (expected a count >= 0)")
        out.append(v)
    return out[0], out[1]
