"""Attenuation in the sampled-data loop against a reference: a realized design (a
:class:`~hsttune.judge.sampled.SampledLoop`) or no control (:class:`SampledOpenLoop`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hsttune.model.grids import band_grid_hz

if TYPE_CHECKING:
    from hsttune.judge.sampled import SampledLoop


@dataclass(frozen=True)
class SampledOpenLoop:
    """No control, as a reference for attenuation on another plant: ``theta/d = Gd(z)``."""

    loop: object  # the SampledLoop whose plant is the reference

    def responses(self, f_hz: np.ndarray) -> dict[str, np.ndarray]:
        return {"theta_d": self.loop.dplant.response(f_hz) / self.loop.plant.inertia_kg_m2}

    def off_poles(self, f: np.ndarray) -> np.ndarray:
        return f


def attenuation_band_db(loop: SampledLoop, reference: SampledLoop, f_hz: float,
                        rel_band: float = 0.02, n: int = 201) -> tuple[float, float]:
    """Worst ``20 log10(|theta/d|_ref / |theta/d|)`` over ``f (1 +- rel_band)``: (dB, Hz).

    The d channel (Gd/I for a ZOH-held d) is common to both and cancels in the ratio,
    which is ``|1 + L| / |1 + L_ref|``: the result does not depend on how d is held."""
    fb = reference.off_poles(loop.off_poles(band_grid_hz(f_hz, rel_band, n)))
    att = 20 * np.log10(np.abs(reference.responses(fb)["theta_d"])
                        / np.abs(loop.responses(fb)["theta_d"]))
    i = int(np.argmin(att))
    return float(att[i]), float(fb[i])
