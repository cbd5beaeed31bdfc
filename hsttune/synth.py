"""Full-order H-infinity synthesis of Sec. IV: rebuild the paper's K(s) of eqs. (14)-(16).

The generalized plant is eq. (12) augmented as eqs. (B15)-(B19): rigid body
with unit inertia, internal disturbance model driven by the noisy measurement,
and the uncertainty weight W(s) of eq. (13).  slycot's Glover-Doyle routine
(``sb10fd``, fixed gamma) gives the 9-state central controller; every result
is checked (closed loop stable, ``||T_zw||_inf < gamma``) because below the
optimum ``sb10fd`` can return a destabilizing controller without an error.
The controller is then factored into the paper's form
``Kp (1 + Ki/s + Kd s) R(s) S(s)``.

Conventions: the H-infinity plant has ``B2 = [0; 1]``, so ``K`` acts on the
inertia-normalized plant ``Gn = I theta/u`` (the loop convention of
:mod:`hsttune.designs`); slycot returns ``u = +K y`` and the paper's
``K = -K_slycot`` (negative feedback).  Frequencies are rad/s inside; block
parameters ending ``_hz`` are Hz.
"""

from __future__ import annotations

import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg

from .blocks import Block, Controller

TWO_PI = 2 * np.pi
SPECS_DIR = Path(__file__).resolve().parent.parent / "specs"
SYNTH_SPECS = {"hinf": "hinf-synthesis.toml"}
GAMMA_REL_TOL = 1e-6  # bisection tolerance on gamma_opt
NORM_REL_TOL = 1e-4  # slack allowed on ||T_zw|| < gamma (numerics near the optimum)
OPT_MARGIN = 1e-3  # 'at the optimum': this far above gamma_opt (Riccati blow-up at it)
LIGHT_ZETA = 0.01  # poles below this damping are internal-model poles
STATE_NAMES = ("theta", "theta_dot", "alpha", "beta1", "beta1_dot", "beta2", "beta2_dot",
               "xw1", "xw2")


class GammaError(ValueError):
    """The requested gamma admits no stabilizing controller (below the optimum)."""


class FormError(ValueError):
    """The synthesized controller does not factor into the paper's form."""


# --------------------------------------------------------------------------
# spec
# --------------------------------------------------------------------------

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
    "synthesis": {"gamma": (0, None), "artificial_damping": (0, 1.0)},
    "disturbance": {"f_hz": (2, None)},
    "weights": {"w_dhat": (3, None), "w_alpha": (0, None), "w_beta1": (0, None),
                "w_beta1dot": (0, None), "w_beta2": (0, None), "w_beta2dot": (0, None)},
    "uncertainty_weight": {"gain": (0, None), "zero_rad_s": (0, None),
                           "f_pole_hz": (0, None), "zeta_pole": (0, 1.0)},
}


def _expected(length: int, upper: float | None) -> str:
    what = "a positive number" if length == 0 else f"a list of {length} positive numbers"
    return what + (f" below {upper:g}" if upper is not None else "")


def _check(path: Path, key: str, value: object, length: int, upper: float | None) -> object:
    """``value`` as float (or tuple of floats), else a one-line ``ValueError``."""
    def ok(x: object) -> bool:
        return (isinstance(x, (int, float)) and not isinstance(x, bool) and bool(np.isfinite(x))
                and x > 0 and (upper is None or x < upper))

    good = ok(value) if length == 0 else (
        isinstance(value, list) and len(value) == length and all(map(ok, value)))
    if not good:
        raise ValueError(f"{path}: {key}: got {value!r} (expected {_expected(length, upper)})")
    return float(value) if length == 0 else tuple(float(x) for x in value)


def load_synth_spec(path: Path | str) -> HinfSpec:
    """Read and validate a synthesis spec; any problem raises a one-line ``ValueError``.

    The message reads ``FILE: KEY: what is wrong (expected ...)``.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ValueError(f"{path}: (file): cannot be read ({e.strerror}) "
                         f"(expected a TOML file)") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: (file): not valid TOML ({e}) (expected TOML)") from None
    allowed = ["name", *SCHEMA]
    for key in data:
        if key not in allowed:
            raise ValueError(f"{path}: {key}: unknown key (expected one of {', '.join(allowed)})")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError(f"{path}: name: got {name!r} (expected a non-empty string)")
    v: dict[str, object] = {}
    for section, keys in SCHEMA.items():
        table = data.get(section)
        if not isinstance(table, dict):
            what = "missing" if table is None else f"got {table!r}"
            raise ValueError(  # noqa: TRY004 - the spec contract is ValueError
                f"{path}: {section}: {what} (expected a table with {', '.join(keys)})")
        for key in table:
            if key not in keys:
                raise ValueError(f"{path}: {section}.{key}: unknown key "
                                 f"(expected one of {', '.join(keys)})")
        for key, (length, upper) in keys.items():
            if key not in table:
                raise ValueError(f"{path}: {section}.{key}: missing "
                                 f"(expected {_expected(length, upper)})")
            v[key] = _check(path, f"{section}.{key}", table[key], length, upper)
    return HinfSpec(
        name=name, gamma=v["gamma"], artificial_damping=v["artificial_damping"],
        f_dist_hz=v["f_hz"], w_dhat=v["w_dhat"],
        w_state=tuple(v[k] for k in ("w_alpha", "w_beta1", "w_beta1dot", "w_beta2", "w_beta2dot")),
        w_gain=v["gain"], w_zero_rad_s=v["zero_rad_s"], w_f_pole_hz=v["f_pole_hz"],
        w_zeta_pole=v["zeta_pole"], text=text)


def spec_path(name: str) -> Path:
    """The spec file of a named synthesis (``hinf``) or a path to a TOML file."""
    if name in SYNTH_SPECS:
        return SPECS_DIR / SYNTH_SPECS[name]
    if name.endswith(".toml"):
        return Path(name)
    raise ValueError(f"{name}: (name): unknown synthesis (expected one of {', '.join(SYNTH_SPECS)}"
                     f" or a .toml file)")


# --------------------------------------------------------------------------
# generalized plant, eqs. (12), (B15)-(B19)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class GeneralizedPlant:
    """``[z; y] = P [w; u]`` in state space; inputs [d~, d, v, u], outputs [z, z~, z_w, y]."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    n_meas: int = 1
    n_con: int = 1

    def split(self) -> tuple[np.ndarray, ...]:
        """``B1, B2, C1, C2, D11, D12, D21, D22``."""
        m, p = self.n_con, self.n_meas
        b, c, d = self.b, self.c, self.d
        return b[:, :-m], b[:, -m:], c[:-p], c[-p:], d[:-p, :-m], d[:-p, -m:], d[-p:, :-m], \
            d[-p:, -m:]


def weight_ss(spec: HinfSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """W(s) of eq. (13) as (Aw, Bw, Cw, Dw), states scaled to order ``wp`` (rad/s)."""
    g, a, wp, zp = spec.w_gain, spec.w_zero_rad_s, TWO_PI * spec.w_f_pole_hz, spec.w_zeta_pole
    # W = g wp^2 (s^2/a^2 + 2 s/a + 1) / (s^2 + 2 zp wp s + wp^2) = dw + (r1 s + r0) / den
    dw = g * wp**2 / a**2
    r1 = g * wp**2 * 2 / a - dw * 2 * zp * wp
    r0 = g * wp**2 - dw * wp**2
    # x1 = wp^2/den u, x2 = s x1 / wp
    aw = np.array([[0.0, wp], [-wp, -2 * zp * wp]])
    bw = np.array([[0.0], [wp]])
    cw = np.array([[r0 / wp**2, r1 / wp]])
    return aw, bw, cw, dw


def generalized_plant(spec: HinfSpec) -> GeneralizedPlant:
    """The 9-state plant of eqs. (12) and (B19) for the weights of ``spec``."""
    eps = spec.artificial_damping
    p1, p2 = (TWO_PI * f for f in spec.f_dist_hz)
    a = np.zeros((9, 9))
    a[0, 1] = 1.0  # theta' = theta_dot ; theta_dot' = u + d + d~  (unit inertia)
    a[2, 2] = -eps  # alpha' = y (integrator, artificially damped)
    for j, p in ((3, p1), (5, p2)):  # beta'' + p^2 beta = y (artificially damped)
        a[j, j + 1] = 1.0
        a[j + 1, j] = -p * p
        a[j + 1, j + 1] = -2 * eps * p
    bd = np.array([1.0, 0.0, 1.0, 0.0, 1.0])  # B_d of eq. (11)
    a[2:7, 0] = bd  # B_d C_2: the internal model is driven by y = theta + ...
    aw, bw, cw, dw = weight_ss(spec)
    a[7:, 7:] = aw
    wd = np.diag(spec.w_dhat)
    b1 = np.zeros((9, 3))
    b1[1, 0] = b1[1, 1] = 1.0
    b1[2:7, 2] = bd  # ... + B_d D_21 v (eq. B19a)
    b1 = b1 @ wd
    b2 = np.zeros((9, 1))
    b2[1, 0] = 1.0
    b2[7:, :] = bw
    c1 = np.zeros((3, 9))
    c1[0, 0] = 1.0
    c1[0, 2:7] = spec.w_state  # z = theta + W_d x_d (eq. B19b)
    c1[2, 7:] = cw[0]  # z_w = W(s) u
    d12 = np.array([[0.0], [1.0], [dw]])  # z~ = u ; z_w
    c2 = np.zeros((1, 9))
    c2[0, 0] = 1.0
    d21 = np.array([[0.0, 0.0, 1.0]]) @ wd  # y = theta + 0.002 v
    b = np.hstack([b1, b2])
    c = np.vstack([c1, c2])
    d = np.block([[np.zeros((3, 3)), d12], [d21, np.zeros((1, 1))]])
    return GeneralizedPlant(a, b, c, d)


# --------------------------------------------------------------------------
# synthesis
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class CentralController:
    """The central controller at ``gamma`` in the paper's sign (``u = -K y``)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    gamma: float
    closed_loop_norm: float  # ||T_zw||_inf achieved (<= gamma)

    def zpk(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Zeros, poles (rad/s) and gain of the SISO controller."""
        return ss_zpk(self.a, self.b, self.c, self.d)


def ss_zpk(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros (finite generalized eigenvalues), poles and gain of a SISO state space."""
    n = a.shape[0]
    poles = np.linalg.eigvals(a)
    m = np.block([[a, b], [c, d]])
    e = np.zeros_like(m)
    e[:n, :n] = np.eye(n)
    z = scipy.linalg.eigvals(m, e)
    zeros = z[np.isfinite(z) & (np.abs(z) < 1e8)]
    roots = np.concatenate([poles, zeros])
    cands = 1j * np.geomspace(0.0137, 1370.0, 25)
    s0 = max(cands, key=lambda s: np.min(np.abs(s - roots)) / abs(s))  # far from every root
    h = (c @ np.linalg.solve(s0 * np.eye(n) - a, b) + d)[0, 0]
    k = h * np.prod(s0 - poles) / np.prod(s0 - zeros)
    return zeros, poles, float(k.real)


def _closed_loop(plant: GeneralizedPlant, ak, bk, ck, dk):
    """Closed loop of ``plant`` with ``u = +K y`` (slycot's sign), D22 = 0."""
    b1, b2, c1, c2, d11, d12, d21, _ = plant.split()
    a = np.block([[plant.a + b2 @ dk @ c2, b2 @ ck], [bk @ c2, ak]])
    b = np.vstack([b1 + b2 @ dk @ d21, bk @ d21])
    c = np.hstack([c1 + d12 @ dk @ c2, d12 @ ck])
    return a, b, c, d11 + d12 @ dk @ d21


def try_gamma(plant: GeneralizedPlant, gamma: float) -> tuple[CentralController | None, str]:
    """The central controller at ``gamma`` if admissible, else ``(None, reason)``.

    Admissible means slycot ``sb10fd`` succeeds, the closed loop is stable and
    ``||T_zw||_inf <= gamma (1 + NORM_REL_TOL)``.
    """
    import control
    from slycot import sb10fd
    from slycot.exceptions import SlycotArithmeticError

    n, m, p = plant.a.shape[0], plant.b.shape[1], plant.c.shape[0]
    try:
        ak, bk, ck, dk, _ = sb10fd(n, m, p, plant.n_con, plant.n_meas, gamma,
                                   plant.a, plant.b, plant.c, plant.d)
    except SlycotArithmeticError as e:
        return None, "slycot sb10fd: " + " ".join(str(e).split())
    cl = _closed_loop(plant, ak, bk, ck, dk)
    re_max = np.linalg.eigvals(cl[0]).real.max()
    if re_max >= 0:
        return None, (f"sb10fd returned a destabilizing controller "
                      f"(closed-loop pole Re {re_max:.3g})")
    norm = float(control.norm(control.ss(*cl), "inf"))
    if norm > gamma * (1 + NORM_REL_TOL):
        return None, f"closed-loop norm {norm:.6g} exceeds gamma"
    return CentralController(ak, -bk, ck, -dk, gamma, norm), ""


def optimal_gamma(plant: GeneralizedPlant, hi: float = 10.0, rel_tol: float = GAMMA_REL_TOL
                  ) -> float:
    """Smallest admissible gamma, by bisection with :func:`try_gamma` (upper bound)."""
    while try_gamma(plant, hi)[0] is None:
        hi *= 4
        if hi > 1e8:
            raise GammaError("no admissible gamma below 1e8: the plant violates the H-inf "
                             "assumptions")
    lo = 0.0
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if try_gamma(plant, mid)[0] is not None else (mid, hi)
    return hi


def central_controller(plant: GeneralizedPlant, gamma: float, gamma_opt: float | None = None
                       ) -> CentralController:
    """The central controller at ``gamma``; :class:`GammaError` if none is admissible."""
    k, why = try_gamma(plant, gamma)
    if k is None:
        g_opt = optimal_gamma(plant, hi=max(gamma, 1.0)) if gamma_opt is None else gamma_opt
        raise GammaError(f"gamma {gamma:g} is below the optimum gamma_opt = {g_opt:.5g}: "
                         f"no stabilizing controller achieves ||T_zw|| < gamma ({why})")
    return k


# --------------------------------------------------------------------------
# the paper's form, eqs. (14)-(16)
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class PaperForm:
    """``Kp (1 + Ki/s + Kd s) R(s) S(s)`` with blocks labelled as in ``designs.hinf``.

    ``residual`` holds what the form drops: the synthesized integrator pole
    (rad/s) and dipole-pole damping ratios, all of the order of the
    artificial damping; the form puts those poles on the imaginary axis.
    """

    controller: Controller
    residual: dict[str, float]


def _pairs(r: np.ndarray) -> list[complex]:
    """Upper-half-plane members of the complex conjugate pairs of ``r``, by modulus."""
    return sorted((x for x in r if x.imag > 1e-9 * abs(x)), key=abs)


def _reals(r: np.ndarray) -> list[float]:
    return sorted((float(x.real) for x in r if abs(x.imag) <= 1e-9 * abs(x)), key=abs)


def _wz(r: complex) -> tuple[float, float]:
    """``(w, zeta)`` of the quadratic with roots ``r``, ``conj(r)`` (rad/s)."""
    return float(abs(r)), float(-r.real / abs(r))


def _wz_real(a: float, b: float) -> tuple[float, float]:
    """``(w, zeta)`` of the quadratic with real roots ``a``, ``b`` (same sign; |zeta| >= 1)."""
    if a * b <= 0:
        raise FormError(f"real roots {a:.4g}, {b:.4g} do not form a second-order factor")
    w = float(np.sqrt(a * b))
    return w, float(-(a + b) / (2 * w))


def paper_form(zeros: np.ndarray, poles: np.ndarray, gain: float) -> PaperForm:
    """Factor a 9-pole, 8-zero controller into the paper's PID, two dipoles, S(s).

    Poles: the real one nearest 0 is the integrator; the two lightly damped
    pairs (``zeta < LIGHT_ZETA``) are the dipole poles; the remaining four
    poles form two second-order factors (complex pairs, or two real poles as
    one factor with ``zeta >= 1``, which happens close to gamma_opt), the
    slower going with the notch zeros (as eq. 16 pairs them), the faster
    being the roll-off.  Zeros: the two real ones are the PID's; the fastest
    pair is the notch; the other two pairs are the dipole zeros, matched to
    the dipole poles in order of frequency.  :class:`FormError` otherwise.
    """
    real_p, real_z = _reals(poles), _reals(zeros)
    cp, cz = _pairs(poles), _pairs(zeros)
    light = [x for x in cp if _wz(x)[1] < LIGHT_ZETA]
    damped = [_wz(x) for x in cp if _wz(x)[1] >= LIGHT_ZETA]
    if len(real_p) % 2 == 1:
        rest = sorted(real_p[1:])
        damped += [_wz_real(x, y) for x, y in zip(rest[::2], rest[1::2])]
    shape = (len(poles), len(zeros), len(real_p) % 2, len(light), len(damped), len(real_z),
             len(cz))
    if shape != (9, 8, 1, 2, 2, 2, 3):
        raise FormError(f"controller is not of the paper's form: (poles, zeros, integrator, "
                        f"dipole pole pairs, other pole factors, real zeros, zero pairs) = "
                        f"{shape} (expected (9, 8, 1, 2, 2, 2, 3))")
    r1, r2 = real_z
    kd = -1.0 / (r1 + r2)  # Kd s^2 + s + Ki = Kd (s - r1)(s - r2)
    ki = kd * r1 * r2
    blocks = [Block("pid", {"kp": 1.0, "ki": ki, "kd": kd}, "pid")]
    residual = {"integrator_pole_rad_s": real_p[0]}
    for i, (z, p) in enumerate(zip(cz[:2], light), start=1):
        wz, zz = _wz(z)
        wp, zp = _wz(p)
        blocks.append(Block("dipole", {"f_zero_hz": wz / TWO_PI, "zeta_zero": zz,
                                       "f_pole_hz": wp / TWO_PI}, f"dipole{i}"))
        residual[f"dipole{i}_pole_zeta"] = zp
    (wn, zn), ((wa, za), (wb, zb)) = _wz(cz[2]), sorted(damped)
    blocks.append(Block("so2", {"f_zero_hz": wn / TWO_PI, "zeta_zero": zn,
                                "f_pole_hz": wa / TWO_PI, "zeta_pole": za}, "notch"))
    blocks.append(Block("lowpass2", {"f_hz": wb / TWO_PI, "zeta": zb}, "rolloff"))
    unit = Controller(tuple(blocks))
    kp = gain / unit.zpk()[2]
    return PaperForm(unit.with_values({"pid.kp": kp}), residual)


# Eqs. (14)-(16) as printed: (parameter, printed value, unit, label); frequencies in rad/s.
PAPER_EQ14_16 = (
    ("pid.kp", "5.945", "", "Kp"), ("pid.ki", "0.063", "", "Ki"), ("pid.kd", "1.683", "", "Kd"),
    ("dipole1.f_zero_hz", "0.946", "rad/s", "R: dipole 1 zero"),
    ("dipole1.zeta_zero", "0.283", "", "R: dipole 1 zero damping"),
    ("dipole1.f_pole_hz", "0.754", "rad/s", "R: dipole 1 pole"),
    ("dipole2.f_zero_hz", "3.746", "rad/s", "R: dipole 2 zero"),
    ("dipole2.zeta_zero", "0.021", "", "R: dipole 2 zero damping"),
    ("dipole2.f_pole_hz", "4.147", "rad/s", "R: dipole 2 pole"),
    ("notch.f_zero_hz", "86.71", "rad/s", "S: notch zero"),
    ("notch.zeta_zero", "0.004", "", "S: notch zero damping"),
    ("notch.f_pole_hz", "42.76", "rad/s", "S: first pole pair"),
    ("notch.zeta_pole", "0.454", "", "S: first pole damping"),
    ("rolloff.f_hz", "58.40", "rad/s", "S: roll-off pole pair"),
    ("rolloff.zeta", "0.862", "", "S: roll-off damping"),
)


@dataclass(frozen=True)
class FactorRow:
    """One printed number of eqs. (14)-(16) against ours (paper units)."""

    key: str
    label: str
    ours: float
    paper: float
    rounding: float  # half a unit of the last printed digit, relative
    unit: str

    @property
    def rel_error(self) -> float:
        return (self.ours - self.paper) / self.paper


def compare_factors(form: PaperForm) -> list[FactorRow]:
    """Our factors against the numbers printed in eqs. (14)-(16)."""
    ours = form.controller.values()
    rows = []
    for key, printed, unit, label in PAPER_EQ14_16:
        decimals = len(printed.split(".")[1]) if "." in printed else 0
        paper = float(printed)
        value = ours[key] * (TWO_PI if unit == "rad/s" else 1.0)
        rows.append(FactorRow(key, label, value, paper, 0.5 * 10.0**-decimals / paper, unit))
    return rows


def match_roots(ours: np.ndarray, ref: np.ndarray) -> list[tuple[complex, complex]]:
    """Pair each reference root with the nearest unused one of ours (greedy)."""
    left = list(ours)
    out = []
    for r in sorted(ref, key=abs):
        j = int(np.argmin([abs(x - r) for x in left]))
        out.append((left.pop(j), r))
    return out


def root_rel_error(pairs: list[tuple[complex, complex]]) -> float:
    """Largest ``|ours - paper| / |paper|`` over the pairs (absolute for a root at 0)."""
    return max(abs(a - b) / (abs(b) if b != 0 else 1.0) for a, b in pairs)


def response_error_db(k1: Controller, k2: Controller, w_rad_s: np.ndarray) -> np.ndarray:
    """``20 log10 |k1/k2|`` (dB) on a grid of rad/s."""
    s = 1j * np.asarray(w_rad_s, dtype=float)
    return 20 * np.log10(np.abs(k1.response(s) / k2.response(s)))


def comparison_grid_rad_s(f_dist_hz: tuple[float, ...], n: int = 4000, rel: float = 0.01
                          ) -> np.ndarray:
    """0.01-100 rad/s, without +-``rel`` around the internal-model poles."""
    w = np.geomspace(0.01, 100.0, n)
    for f in f_dist_hz:
        w = w[np.abs(w / (TWO_PI * f) - 1) > rel]
    return w


# --------------------------------------------------------------------------
# the whole synthesis
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class HinfDesign:
    """Result of :func:`synthesize`."""

    spec: HinfSpec
    gamma: float
    gamma_opt: float
    central: CentralController
    form: PaperForm


def synthesize(spec: HinfSpec, gamma: float | None = None, optimal: bool = False) -> HinfDesign:
    """Central controller at ``gamma`` (default ``spec.gamma``), factored into eq. (14)'s form.

    ``optimal=True`` synthesizes at ``gamma_opt (1 + OPT_MARGIN)`` instead.  Raises
    :class:`GammaError` for a gamma below the optimum.
    """
    plant = generalized_plant(spec)
    g = spec.gamma if gamma is None else float(gamma)
    g_opt = optimal_gamma(plant, hi=g)
    if optimal:
        g = g_opt * (1 + OPT_MARGIN)
    central = central_controller(plant, g, g_opt)
    return HinfDesign(spec, g, g_opt, central, paper_form(*central.zpk()))


FACTOR_HEADER = ("| factor | parameter | ours | paper | rel. error | printed rounding "
                 "| within rounding |")
REPORT_NOTES = {
    "factors": ("The 9-state central controller is the final K(s). Its integrator and dipole "
                "poles carry the artificial damping (residuals below); the paper's form puts "
                "them on the axis."),
    "rounding": ("\"printed rounding\" is half a unit of the last printed digit, relative; "
                 "\"no\" marks a factor that differs from the printed one by more than that."),
    "analysis": ("The paper's text (Sec. IV): 1.5 Hz crossover, 37 deg phase margin, 5.1 dB gain "
                 "margin, about 21 dB suppression at 14 Hz, 40 dB more attenuation at 0.12 and "
                 "0.66 Hz than the original. \"central\" is the synthesized controller as it is, "
                 "with the artificially damped poles; the exact attenuation at 0.12 and 0.66 Hz "
                 "is finite for it and for eq. (14), whose printed poles 0.754 and 4.147 rad/s "
                 "miss 2 pi 0.12 and 2 pi 0.66 by 2e-5 relative."),
}


def report_text(design: HinfDesign, metrics: dict, roots: dict, db_err: float,
                figures: list[str]) -> str:
    """report.md of ``run_cli``: factors, poles/zeros and the full analysis, against the paper."""
    from .report import metrics_table

    sp, c = design.spec, design.central
    head = (f"Spec `{sp.name}`; gamma = {design.gamma:g} (paper 4.39), optimum gamma_opt = "
            f"{design.gamma_opt:.5g} (bisection, rel. tol {GAMMA_REL_TOL:g}); achieved "
            f"||T_zw||_inf = {c.closed_loop_norm:.5g}. Artificial damping "
            f"{sp.artificial_damping:g}. Regenerate with `hsttune synth hinf`.")
    lines = ["# Full-order H-infinity synthesis of Sec. IV, rebuilt", "", head, "",
             "## Factors against eqs. (14)-(16)", "", REPORT_NOTES["factors"], "",
             FACTOR_HEADER, "|---|---|---|---|---|---|---|"]
    for r in compare_factors(design.form):
        unit = f" ({r.unit})" if r.unit else ""
        ok = "yes" if abs(r.rel_error) <= r.rounding else "no"
        lines.append(f"| {r.label}{unit} | `{r.key}` | {r.ours:.6g} | {r.paper:g} | "
                     f"{r.rel_error:+.2e} | {r.rounding:.1e} | {ok} |")
    resid = ", ".join(f"{k} = {v:.3g}" for k, v in design.form.residual.items())
    lines += ["", REPORT_NOTES["rounding"], "", f"Residuals of the central controller: {resid}.",
              "", "## Poles and zeros (rad/s) against the published K(s)", "",
              "| | ours | published | relative error |", "|---|---|---|---|"]
    for kind, pairs in roots.items():
        for a, b in pairs:
            err = abs(a - b) / (abs(b) if b != 0 else 1)
            lines.append(f"| {kind} | {a.real + 0:.5g} {a.imag:+.5g}j | "
                         f"{b.real + 0:.5g} {b.imag:+.5g}j | {err:.2e} |")
    db = (f"Largest |20 log10 |K_ours / K_paper|| over 0.01-100 rad/s (outside +-1 % of the "
          f"dipole poles): {db_err:.3g} dB.")
    lines += ["", db, "", "## Analysis (delay model `paper`, full flexible plant)", "",
              REPORT_NOTES["analysis"], "", metrics_table(metrics), "", "## Figures", ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def run_cli(name: str, out: Path, gamma: float | None = None, figures: bool = True) -> int:
    """``hsttune synth NAME``: synthesize, write ``out/design.json`` and ``out/report.md``.

    Returns the exit status: 0 written; 1 no admissible controller at
    ``gamma``, or one not of the paper's form (``out`` left as it was);
    2 bad input (spec file, key or value).
    """
    from .analysis import analyze
    from .designio import controller_from_zpk_json, text_hash, zpk_json
    from .designs import published
    from .loop import Loop
    from .outputs import atomic_dir, write_json
    from .report import write_figures

    try:
        spec = load_synth_spec(spec_path(name))
        design = synthesize(spec, gamma)
    except (GammaError, FormError) as e:
        print(f"hsttune synth {name}: {e}; {out}/ left as it was", file=sys.stderr)
        return 1
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    zpk = zpk_json(*design.form.controller.zpk())
    ours = controller_from_zpk_json(zpk)
    pub = published("hinf")
    ref = Loop.of(published("original"))
    raw = design.central.zpk()
    loops = {"H-inf rebuilt": Loop.of(ours), "H-inf published (eqs. 14-16)": Loop.of(pub),
             "central (damped poles)": Loop.of(controller_from_zpk_json(zpk_json(*raw)))}
    metrics = {k: analyze(lp, ref) for k, lp in loops.items()}
    zo, po, _ = ours.zpk()
    zp, pp, _ = pub.zpk()
    roots = {"zero": match_roots(zo, zp), "pole": match_roots(po, pp)}
    w = comparison_grid_rad_s(spec.f_dist_hz)
    db_err = float(np.abs(response_error_db(ours, pub, w)).max())
    with atomic_dir(Path(out)) as tmp:
        write_json(tmp / "design.json", {
            "spec": {"name": spec.name, "sha256": text_hash(spec.text)},
            "parameters": design.form.controller.values(),
            "controller": {"zpk": zpk},
            "gamma": design.gamma,
            "gamma_opt": design.gamma_opt,
            "metrics": metrics["H-inf rebuilt"].to_json(),
            "synthesis": {"central_zpk": zpk_json(*raw),
                          "closed_loop_hinf_norm": design.central.closed_loop_norm,
                          "residual": design.form.residual,
                          "states": list(STATE_NAMES)},
        })
        figs = write_figures({k: loops[k] for k in list(loops)[:2]} | {"original": ref}, tmp) \
            if figures else []
        (tmp / "report.md").write_text(report_text(design, metrics, roots, db_err, figs))
    print(f"wrote {out}/design.json and report.md (gamma {design.gamma:g}, "
          f"gamma_opt {design.gamma_opt:.5g})")
    return 0
