"""The paper's published controllers as named designs (loop convention of eq. 7).

``K(s)`` acts on the inertia-normalized plant ``Gn = I theta/u``; the wheel
torque is ``u = -I K(s) D(s) theta`` with ``D`` the delay model.
"""

from __future__ import annotations

from hsttune.model.blocks import Block, Controller
from hsttune.model.plant import TWO_PI

# Symmetric 3-tap FIR [a, 1-2a, a] at 40 Hz in the rate path of the original
# controller.  The paper gives no coefficients; ``a`` is fitted so that the
# loop-gain peak of the 13.2 Hz mode is -2.3 dB (the paper's "2.3-dB gain
# suppression") under the default delay model; see tests/test_published.py
# and the README's modelling assumptions.
FIR_A = 0.2946


def _dipoles(z1_hz, zeta1, p1_hz, z2_hz, zeta2, p2_hz) -> tuple[Block, Block]:
    return (
        Block("dipole", {"f_zero_hz": z1_hz, "zeta_zero": zeta1, "f_pole_hz": p1_hz}, "dipole1"),
        Block("dipole", {"f_zero_hz": z2_hz, "zeta_zero": zeta2, "f_pole_hz": p2_hz}, "dipole2"),
    )


def original() -> Controller:
    """On-board PID, Kp 9, Ki 0.05, Kd 0.5, FIR in the rate path."""
    return Controller((Block("pid_fir", {"kp": 9.0, "ki": 0.05, "kd": 0.5, "fir_a": FIR_A},
                             "pid"),))


def classical_pid() -> Controller:
    """First classical attempt: eq. (6) dipoles + PID with the same FIR."""
    return Controller(
        (Block("pid_fir", {"kp": 7.720, "ki": 0.492, "kd": 0.948, "fir_a": FIR_A}, "pid"),)
        + _dipoles(0.124, 0.364, 0.120, 0.612, 0.127, 0.660)
    )


def classical() -> Controller:
    """Eqs. (7)-(8): PID R(s) S(s), the structural filter replacing the FIR."""
    return Controller(
        (Block("pid", {"kp": 7.720, "ki": 0.492, "kd": 0.948}, "pid"),)
        + _dipoles(0.124, 0.364, 0.120, 0.612, 0.127, 0.660)
        + (Block("so2", {"f_zero_hz": 87 / TWO_PI, "zeta_zero": 0.001,
                         "f_pole_hz": 45 / TWO_PI, "zeta_pole": 0.70}, "notch"),)
    )


def hinf() -> Controller:
    """Eqs. (14)-(16): the published Glover-Doyle H-infinity controller."""
    return Controller(
        (Block("pid", {"kp": 5.945, "ki": 0.063, "kd": 1.683}, "pid"),)
        + _dipoles(0.946 / TWO_PI, 0.283, 0.754 / TWO_PI, 3.746 / TWO_PI, 0.021, 4.147 / TWO_PI)
        + (Block("so2", {"f_zero_hz": 86.71 / TWO_PI, "zeta_zero": 0.004,
                         "f_pole_hz": 42.76 / TWO_PI, "zeta_pole": 0.454}, "notch"),
           Block("lowpass2", {"f_hz": 58.40 / TWO_PI, "zeta": 0.862}, "rolloff"))
    )


PUBLISHED = {
    "original": original,
    "classical-pid": classical_pid,
    "classical": classical,
    "hinf": hinf,
}


def published(name: str) -> Controller:
    try:
        return PUBLISHED[name]()
    except KeyError:
        raise ValueError(f"unknown design {name!r} "
                         f"(expected one of {', '.join(PUBLISHED)})") from None
