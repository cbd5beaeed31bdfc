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
:mod:`hsttune.model.designs`); slycot returns ``u = +K y`` and the paper's
``K = -K_slycot`` (negative feedback).  Frequencies are rad/s inside; block
parameters ending ``_hz`` are Hz.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from hsttune.model.blocks import Block, Controller
from hsttune.model.plant import TWO_PI, StateSpace
from hsttune.spec.synthspec import HinfSpec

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

    def split(self) -> "Partition":
        """The partitioned matrices ``B1, B2, C1, C2, D11, D12, D21, D22``."""
        m, p = self.n_con, self.n_meas
        b, c, d = self.b, self.c, self.d
        return Partition(b[:, :-m], b[:, -m:], c[:-p], c[-p:], d[:-p, :-m], d[:-p, -m:],
                         d[-p:, :-m], d[-p:, -m:])


@dataclass(frozen=True)
class Partition:
    """A generalized plant's matrices split by [w; u] inputs and [z; y] outputs."""

    b1: np.ndarray
    b2: np.ndarray
    c1: np.ndarray
    c2: np.ndarray
    d11: np.ndarray
    d12: np.ndarray
    d21: np.ndarray
    d22: np.ndarray


def weight_ss(spec: HinfSpec) -> StateSpace:
    """W(s) of eq. (13) in state space, states scaled to order ``wp`` (rad/s)."""
    g, a, wp, zp = spec.w_gain, spec.w_zero_rad_s, TWO_PI * spec.w_f_pole_hz, spec.w_zeta_pole
    # W = g wp^2 (s^2/a^2 + 2 s/a + 1) / (s^2 + 2 zp wp s + wp^2) = dw + (r1 s + r0) / den
    dw = g * wp**2 / a**2
    r1 = g * wp**2 * 2 / a - dw * 2 * zp * wp
    r0 = g * wp**2 - dw * wp**2
    # x1 = wp^2/den u, x2 = s x1 / wp
    aw = np.array([[0.0, wp], [-wp, -2 * zp * wp]])
    bw = np.array([[0.0], [wp]])
    cw = np.array([[r0 / wp**2, r1 / wp]])
    return StateSpace(aw, bw, cw, np.array([[dw]]))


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
    w = weight_ss(spec)
    aw, bw, cw, dw = w.a, w.b, w.c, float(w.d[0, 0])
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


def _closed_loop(plant: GeneralizedPlant, ak, bk, ck, dk) -> StateSpace:
    """Closed loop of ``plant`` with ``u = +K y`` (slycot's sign), D22 = 0."""
    q = plant.split()
    a = np.block([[plant.a + q.b2 @ dk @ q.c2, q.b2 @ ck], [bk @ q.c2, ak]])
    b = np.vstack([q.b1 + q.b2 @ dk @ q.d21, bk @ q.d21])
    c = np.hstack([q.c1 + q.d12 @ dk @ q.c2, q.d12 @ ck])
    return StateSpace(a, b, c, q.d11 + q.d12 @ dk @ q.d21)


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
    re_max = np.linalg.eigvals(cl.a).real.max()
    if re_max >= 0:
        return None, (f"sb10fd returned a destabilizing controller "
                      f"(closed-loop pole Re {re_max:.3g})")
    norm = float(control.norm(control.ss(cl.a, cl.b, cl.c, cl.d), "inf"))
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
