"""The eq. (9) scenario and the eq. (13) weight: data of the HST problem, in the model layer.

``d(t) = 0.2 sin(2 pi 0.12 t) + 0.2 sin(2 pi 0.66 t)`` N m (eq. 9) drives the
time responses, the transient requirement and the torque check; the pointing
requirement is 0.007 arcsec (Sec. I); the wheel limit 2.5 N m (Sec. III).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RAD_TO_ARCSEC = 180.0 / np.pi * 3600.0
DISTURBANCE_HZ = (0.12, 0.66)  # eq. (3)
DISTURBANCE_AMPLITUDE_NM = 0.2  # eq. (9)
POINTING_REQ_ARCSEC = 0.007  # Sec. I
TORQUE_LIMIT_NM = 2.5  # Sec. III


def weight_eq13(s: np.ndarray) -> np.ndarray:
    """W(s) of eq. (13), the multiplicative-uncertainty weight of the H-inf design."""
    w = 2 * np.pi * 13.8
    return 0.532 * (s / 30 + 1) ** 2 / ((s / w) ** 2 + 2 * 0.004 * s / w + 1)


SCENARIO_KINDS = ("sines", "step", "impulse")
SCENARIO_INPUTS = ("disturbance", "reference")


@dataclass(frozen=True)
class Scenario:
    """A spec's time-domain input (``[scenario]``): a sum of sines, a step or an impulse
    entering at the disturbance (the output is ``y``) or at the reference (the output is
    the error ``e = r - y``), run from rest for ``duration_s`` and read every ``dt_s``.
    Eq. (9) is ``Scenario("sines", "disturbance", (0.2, 0.2), (0.12, 0.66), 200, 0.005)``."""

    kind: str
    input: str = "disturbance"
    amplitudes: tuple[float, ...] = (1.0,)
    f_hz: tuple[float, ...] = ()
    duration_s: float = 200.0
    dt_s: float = 0.005

    def laplace(self, s: np.ndarray) -> np.ndarray:
        """The input's Laplace transform at ``s`` (numpy)."""
        s = np.asarray(s, dtype=complex)
        if self.kind == "impulse":
            return np.full(s.shape, self.amplitudes[0], dtype=complex)
        if self.kind == "step":
            return self.amplitudes[0] / s
        return sum(a * (2 * np.pi * f) / (s**2 + (2 * np.pi * f) ** 2)
                   for a, f in zip(self.amplitudes, self.f_hz))

    def signal(self, t: np.ndarray) -> np.ndarray:
        """The input at times ``t`` (the impulse: 0 after t = 0)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "impulse":
            return np.zeros_like(t)
        if self.kind == "step":
            return np.full_like(t, self.amplitudes[0])
        return sum(a * np.sin(2 * np.pi * f * t) for a, f in zip(self.amplitudes, self.f_hz))

    def describe(self) -> str:
        where = "at the disturbance input (output y)" if self.input == "disturbance" else \
            "at the reference (output the error r - y)"
        if self.kind == "sines":
            what = " + ".join(f"{a:g} sin(2π {f:g} t)" for a, f in zip(self.amplitudes, self.f_hz))
        else:
            what = f"a {self.kind} of size {self.amplitudes[0]:g}"
        return f"{what} {where}, {self.duration_s:g} s from rest"

    def to_json(self) -> dict:
        return {"kind": self.kind, "input": self.input, "amplitudes": list(self.amplitudes),
                "f_hz": list(self.f_hz), "duration_s": self.duration_s, "dt_s": self.dt_s,
                "description": self.describe()}
