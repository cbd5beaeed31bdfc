"""The eq. (9) scenario and the eq. (13) weight: data of the HST problem, in the model layer.

``d(t) = 0.2 sin(2 pi 0.12 t) + 0.2 sin(2 pi 0.66 t)`` N m (eq. 9) drives the
time responses, the transient requirement and the torque check; the pointing
requirement is 0.007 arcsec (Sec. I); the wheel limit 2.5 N m (Sec. III).
"""

from __future__ import annotations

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
