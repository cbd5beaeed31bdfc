"""design.json: the exchange format of every design hsttune writes.

``controller.zpk = {"gain": k, "zeros": [[re, im], ...], "poles": [[re, im], ...]}``,
continuous time in rad/s, ``K(s) = k prod(s - z) / prod(s - p)``, in the loop
convention of eqs. (7) and (14): K acts on the inertia-normalized plant,
``L(s) = K(s) [1/s^2 + sum K_i/(s^2 + 2 zeta w_i s + w_i^2)] D(s)``, negative
feedback.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hsttune.model.blocks import Controller, ZpkBlock


def zpk_json(zeros: np.ndarray, poles: np.ndarray, gain: float) -> dict:
    def pairs(r):
        r = sorted(np.asarray(r, dtype=complex), key=lambda x: (abs(x), x.imag))
        return [[float(x.real), float(x.imag)] for x in r]

    return {"gain": float(gain), "zeros": pairs(zeros), "poles": pairs(poles)}


def controller_from_zpk_json(d: dict) -> Controller:
    z = tuple(complex(a, b) for a, b in d["zeros"])
    p = tuple(complex(a, b) for a, b in d["poles"])
    return Controller((ZpkBlock(z, p, float(d["gain"])),))


def read_design(path: Path) -> tuple[dict, Controller]:
    """The design.json dict and its controller rebuilt from ``controller.zpk``."""
    d = json.loads(Path(path).read_text())
    return d, controller_from_zpk_json(d["controller"]["zpk"])
