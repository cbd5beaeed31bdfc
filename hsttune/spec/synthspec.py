"""Synthesis specs (``hsttune synth``): the weights of Sec. IV, read by the one reader.

The shipped spec ``hinf-synthesis.toml`` is package data (``importlib.resources``),
so ``hsttune synth hinf`` works from an installed wheel; ``specs/hinf-synthesis.toml``
links to it.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from hsttune.spec.reader import Reader, SpecError, read_text

SYNTH_SPECS = {"hinf": "hinf-synthesis.toml"}


@dataclass(frozen=True)
class HinfSpec:
    """The weights of Sec. IV (see ``specs/hinf-synthesis.toml``).

    Attributes
    ----------
    gamma : design bound of eq. (B20).
    artificial_damping : damping ratio put on the internal-model poles
        (the integrator pole moves to ``-artificial_damping`` rad/s).
    f_dist_hz : disturbance frequencies p_i / 2 pi (Hz).
    w_dhat : weights on ``[d~, d, v]``.
    w_state : weights on ``[alpha, beta1, beta1', beta2, beta2']``.
    w_gain, w_zero_rad_s, w_f_pole_hz, w_zeta_pole : W(s) of eq. (13).
    """

    name: str
    gamma: float
    artificial_damping: float
    f_dist_hz: tuple[float, ...]
    w_dhat: tuple[float, float, float]
    w_state: tuple[float, float, float, float, float]
    w_gain: float
    w_zero_rad_s: float
    w_f_pole_hz: float
    w_zeta_pole: float
    text: str = field(default="", repr=False)


# section -> key -> (list length, 0 for a scalar; exclusive upper bound or None)
SCHEMA: dict[str, dict[str, tuple[int, float | None]]] = {
    # gamma below GAMMA_MAX: 1e300 ended "no admissible gamma below 1e8" (exit 1), a
    # bad input, not an infeasible plant (the paper's gamma is 4.39)
    "synthesis": {"gamma": (0, 1e6), "artificial_damping": (0, 1.0)},
    "disturbance": {"f_hz": (2, None)},
    "weights": {"w_dhat": (3, None), "w_alpha": (0, None), "w_beta1": (0, None),
                "w_beta1dot": (0, None), "w_beta2": (0, None), "w_beta2dot": (0, None)},
    "uncertainty_weight": {"gain": (0, None), "zero_rad_s": (0, None),
                           "f_pole_hz": (0, None), "zeta_pole": (0, 1.0)},
}



def _expected(length: int, upper: float | None) -> str:
    what = "a positive number" if length == 0 else f"a list of {length} positive numbers"
    return what + (f" below {upper:g}" if upper is not None else "")


def _value(r: Reader, key: str, value: object, length: int, upper: float | None) -> object:
    """``value`` as float (or tuple of floats), else a one-line :class:`SpecError`."""
    def ok(x: object) -> bool:
        return (isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                and x > 0 and (upper is None or x < upper))

    good = ok(value) if length == 0 else (
        isinstance(value, list) and len(value) == length and all(map(ok, value)))
    if not good:
        raise r.fail(key, f"is {value!r} (expected {_expected(length, upper)})")
    return float(value) if length == 0 else tuple(float(x) for x in value)


def load_synth_spec(path: Path | str) -> HinfSpec:
    """Read and validate a synthesis spec (raises :class:`SpecError`, a ``ValueError``).

    The message reads ``FILE: KEY: what is wrong (expected ...)``, as for tuning specs.
    """
    r = Reader(str(path))
    text = read_text(path, "a TOML synthesis spec")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise r.fail("(file)", f"not valid TOML: {e} (expected TOML text)") from None
    r.check_keys(data, {"name", *SCHEMA}, "")
    name = r.string(data, "name", "")
    if not name:
        raise r.fail("name", "is empty (expected a non-empty string)")
    v: dict[str, object] = {}
    for section, keys in SCHEMA.items():
        if section not in data:
            raise r.fail(section, f"missing (expected a table with {', '.join(keys)})")
        table = r.table(data, section, "")
        r.check_keys(table, set(keys), section + ".")
        for key, (length, upper) in keys.items():
            if key not in table:
                raise r.fail(f"{section}.{key}", f"missing (expected {_expected(length, upper)})")
            v[key] = _value(r, f"{section}.{key}", table[key], length, upper)
    return HinfSpec(
        name=name, gamma=v["gamma"], artificial_damping=v["artificial_damping"],
        f_dist_hz=v["f_hz"], w_dhat=v["w_dhat"],
        w_state=tuple(v[k] for k in ("w_alpha", "w_beta1", "w_beta1dot", "w_beta2", "w_beta2dot")),
        w_gain=v["gain"], w_zero_rad_s=v["zero_rad_s"], w_f_pole_hz=v["f_pole_hz"],
        w_zeta_pole=v["zeta_pole"], text=text)


def spec_path(name: str) -> Path:
    """The spec file of a named synthesis (``hinf``, package data) or a path to a TOML file."""
    if name in SYNTH_SPECS:
        return Path(str(resources.files("hsttune.spec") / "data" / SYNTH_SPECS[name]))
    if name.endswith(".toml"):
        return Path(name)
    raise SpecError(f"{name}: (name): unknown synthesis (expected one of "
                    f"{', '.join(SYNTH_SPECS)} or a .toml file)")
