"""The flown controller: the 40 Hz digital realization K(z) of a :class:`Controller`.

Every block is discretized on its own, one second-order section (SOS) at a
time, in ``w = z^-1``: a section is ``(b0 + b1 w + b2 w^2) / (1 + a1 w + a2 w^2)``.

* PID ``Kp (1 + Ki/s + Kd s)`` -> ``Kp [1 + I(w) + D(w)]`` in one section over
  ``1 - w`` (a pole exactly at z = 1).  Integrator ``I = Ki T / (1 - w)``
  (``Ki T z/(z-1)``, matched) or ``Ki T/2 (1 + w)/(1 - w)`` (tustin).  Derivative
  ``D = Kd (1 - w)/T`` (backward) or ``g (1 - w)/(1 - beta w)`` (filtered, pole
  ``derivative_pole_hz``); never Tustin of an ideal derivative (a pole at z = -1).
* ``pid_fir``: the FIR ``a + (1-2a) w + a w^2`` is exact in z; the degree-4
  numerator is split into the PID section and an FIR section.
* dipole: denominator ``1 - 2 cos(pT) w + w^2`` exactly (a2 = 1: poles on the
  unit circle at the disturbance frequency), numerator by ``method``.
* ``matched``: every root r -> e^{rT}, zeros at s = infinity -> z = -1, gain
  matched at DC.  ``tustin``: ``s = c (1 - w)/(1 + w)``, ``c = w0 / tan(w0 T/2)``
  prewarped per section and, inside it, per quadratic factor: the numerator at
  its own natural frequency, the denominator at its own, so that every lightly
  damped pair (dipole pole and zero, notch zero and pole) lands exactly where it
  belongs.  (One prewarp per section at the notch zero, 13.8 Hz, would move the
  committed H-inf notch's 4.7 Hz pole pair to 7.3 Hz.)  DC gain is kept exactly.
* :class:`ZpkBlock`: roots grouped into pairs, poles paired with the nearest
  zeros; a pole at 0 -> the PID section; axis poles -> unit-circle sections;
  zeros in excess of poles (an ideal derivative) -> differencing poles at z = 0.

Coefficients are stored rounded to the word length (``float(np.float32(x))``),
the overall gain folded into the first section.  Frequencies are rad/s inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from hsttune.model.blocks import Controller, ZpkBlock
from hsttune.model.plant import COMPUTE_DELAY_S, SAMPLE_PERIOD_S, TWO_PI

METHODS = ("matched", "tustin")
DERIVATIVES = ("backward", "filtered")
WORDS = {"float32": np.float32, "float64": np.float64}


@dataclass(frozen=True)
class Implementation:
    """How K(s) is turned into code: sampling, delay, mapping, derivative, word, form."""

    sample_s: float = SAMPLE_PERIOD_S
    compute_delay_s: float = COMPUTE_DELAY_S
    method: str = "matched"
    derivative: str = "backward"
    derivative_pole_hz: float = 0.0
    word: str = "float32"
    form: str = "cascade"

    def __post_init__(self) -> None:
        for name, ok in (("method", METHODS), ("derivative", DERIVATIVES), ("word", tuple(WORDS)),
                         ("form", ("cascade",))):  # parallel: Realization.parallel()
            if getattr(self, name) not in ok:
                raise ValueError(f"{name} {getattr(self, name)!r}: expected one of {ok}")
        if self.derivative == "filtered" and not self.derivative_pole_hz > 0:
            raise ValueError("a filtered derivative needs derivative_pole_hz > 0")
        if not 0 <= self.compute_delay_s <= self.sample_s:
            raise ValueError("compute_delay_s must lie in [0, sample_s]")


@dataclass(frozen=True)
class Section:
    """``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``, a0 = 1."""

    b: tuple[float, float, float]
    a: tuple[float, float, float]
    label: str
    kind: str

    def response_w(self, w: np.ndarray) -> np.ndarray:
        return _pval(self.b, w) / _pval(self.a, w)

    def poles_z(self) -> np.ndarray:  # roots in z of z^2 a(1/z), z = 0 included
        return np.roots(np.trim_zeros(np.asarray(self.a), "f")).astype(complex)

    def zeros_z(self) -> np.ndarray:
        return np.roots(np.trim_zeros(np.asarray(self.b), "f")).astype(complex)


@dataclass(frozen=True)
class ParallelForm:
    """``K(z) = sum_n direct[n] z^-n + sum_j sections[j]`` (partial fractions, float64)."""

    sample_s: float
    direct: tuple[float, ...]
    sections: tuple[Section, ...]

    def response(self, f_hz: np.ndarray) -> np.ndarray:
        w = _w(f_hz, self.sample_s)
        out = _pval(self.direct, w) if self.direct else np.zeros_like(w)
        for s in self.sections:
            out = out + s.response_w(w)
        return out


@dataclass(frozen=True)
class Realization:
    """K(z): a cascade of SOS with coefficients exactly as stored in the flight word."""

    sample_s: float
    sections: tuple[Section, ...]
    implementation: Implementation
    notes: tuple[str, ...] = ()

    def sos(self) -> np.ndarray:
        """(n, 6) array ``[b0, b1, b2, a0, a1, a2]`` (scipy.signal's convention)."""
        return np.array([list(s.b) + list(s.a) for s in self.sections], dtype=float).reshape(-1, 6)

    def response(self, f_hz: np.ndarray) -> np.ndarray:
        """``K(e^{j 2 pi f T})`` at ``f_hz`` (numpy, any shape): each section by Horner's
        rule, all sections at once (the same arithmetic as one section at a time)."""
        w = _w(f_hz, self.sample_s)
        b, a = self._coefficients
        if not len(b):
            return np.ones_like(w)
        ww = w[..., None]
        sec = (((b[:, 2] * ww + b[:, 1]) * ww + b[:, 0])
               / ((a[:, 2] * ww + a[:, 1]) * ww + a[:, 0]))
        out = np.ones_like(w)
        for j in range(sec.shape[-1]):  # the product in cascade order
            out = out * sec[..., j]
        return out

    @cached_property
    def _coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) numerators and denominators, ascending powers of z^-1."""
        b = np.array([list(s.b) for s in self.sections], dtype=float).reshape(-1, 3)
        a = np.array([list(s.a) for s in self.sections], dtype=float).reshape(-1, 3)
        return b, a

    def poles_z(self) -> np.ndarray:
        return self._roots[0].copy()

    def zeros_z(self) -> np.ndarray:
        return self._roots[1].copy()

    @cached_property
    def _roots(self) -> tuple[np.ndarray, np.ndarray]:
        """The sections' poles and zeros in z, once (the robust check asks ~8 times per
        member of the set, each member's loop with the same realization)."""
        none = [np.zeros(0, complex)]
        return (np.concatenate([s.poles_z() for s in self.sections] or none),
                np.concatenate([s.zeros_z() for s in self.sections] or none))

    def to_json(self) -> dict:
        im = self.implementation
        return {"sample_s": self.sample_s, "sos": self.sos().tolist(),
                "labels": [s.label for s in self.sections],
                "kinds": [s.kind for s in self.sections],
                "method": im.method, "derivative": im.derivative,
                "derivative_pole_hz": im.derivative_pole_hz, "word": im.word, "form": im.form,
                "compute_delay_s": im.compute_delay_s, "notes": list(self.notes)}

    @staticmethod
    def from_json(d: dict) -> "Realization":
        im = Implementation(float(d["sample_s"]), float(d.get("compute_delay_s", COMPUTE_DELAY_S)),
                            d["method"], d["derivative"], float(d.get("derivative_pole_hz", 0.0)),
                            d["word"], d.get("form", "cascade"))
        rows = [[float(x) for x in row] for row in d["sos"]]
        if any(r[3] != 1.0 for r in rows):
            raise ValueError("every section needs a0 = 1")
        kinds = d.get("kinds", ["section"] * len(rows))
        secs = tuple(Section(tuple(r[:3]), tuple(r[3:]), lab, kind)
                     for r, lab, kind in zip(rows, d["labels"], kinds))
        return Realization(im.sample_s, secs, im, tuple(d.get("notes", ())))

    def parallel(self) -> ParallelForm:
        """Partial fractions of K(z): ``k + sum c_m z^-m`` (the poles at z = 0) plus, per
        cascade denominator (the same exactly representable one), ``sum rho/(z - p)``.

        Residues ``rho = lim (z - p) K(z)`` come from the cascade factors evaluated at
        each pole, never from the ill-conditioned direct-form polynomial; float64
        numerators; repeated poles are refused.
        """
        poles = []  # (section, pole, the section's other pole; 0 for a first-order one)
        for j, s in enumerate(self.sections):
            p = np.concatenate([s.poles_z(), np.zeros(2)])[:2]
            poles += [(j, complex(p[i]), complex(p[1 - i])) for i in (0, 1) if p[i] != 0]
        allp = np.array([q for _, q, _ in poles])
        if (len(allp) > 1
                and (np.abs(allp[:, None] - allp[None, :]) + np.eye(len(allp))).min() < 1e-12):
            raise ValueError("repeated pole: no simple partial-fraction form")
        terms: dict[int, list] = {}
        for j, q, other in poles:
            r = complex(np.prod([np.polyval(s.b, q) for s in self.sections]))
            for m, s in enumerate(self.sections):
                r /= np.polyval(s.a, q) if m != j else q - other
            terms.setdefault(j, []).append((q, r))
        sec = []
        for j, lst in sorted(terms.items()):
            (p1, r1), (p2, r2) = lst if len(lst) == 2 else (lst[0], (0.0, 0.0))
            b = (0.0, float(np.real(r1 + r2)), float(np.real(-(r1 * p2 + r2 * p1))))
            sec.append(Section(b, self.sections[j].a, self.sections[j].label + ".parallel",
                               self.sections[j].kind))
        q = sum(2 - _degree(s.a) for s in self.sections)  # poles at z = 0
        m = 2 * q + 4
        wk = 0.5 * np.exp(-2j * np.pi * np.arange(m) / m)  # |z| = 2: clear of all poles
        e = (np.prod([s.response_w(wk) for s in self.sections], axis=0)
             - sum(s.response_w(wk) for s in sec))
        direct = tuple(float(np.real(np.mean(e * wk ** (-n)))) for n in range(q + 1))
        return ParallelForm(self.sample_s, direct, tuple(sec))

    def to_control(self):
        """python-control ``TransferFunction`` in z, ``dt = sample_s``.  python-control
        multiplies the sections out: a float64 direct form, ~1e-5 relative next to the
        dipoles; judge with the cascade (:meth:`response`), not with this."""
        import control

        tf = control.tf([1.0], [1.0], self.sample_s)
        for s in self.sections:
            tf = tf * control.tf(list(s.b), list(s.a), self.sample_s)
        return tf


# --------------------------------------------------------------------------
# polynomial helpers (ascending powers of w = z^-1)
# --------------------------------------------------------------------------

def _w(f_hz: np.ndarray, t_s: float) -> np.ndarray:
    return np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * t_s)


def _pval(c, w):
    """``sum c_n w^n`` (Horner)."""
    out = np.zeros_like(np.asarray(w, dtype=complex))
    for x in reversed(tuple(c)):
        out = out * w + x
    return out


def _degree(c) -> int:
    return int(np.nonzero(np.asarray(c, dtype=float))[0].max(initial=0))


def _pad3(c) -> np.ndarray:
    c = np.real(np.asarray(c, dtype=complex))
    if len(c) > 3 and np.any(np.abs(c[3:]) > 1e-12 * np.abs(c).max()):
        raise ValueError("section of order > 2")
    return np.concatenate([c, np.zeros(3)])[:3]


def poly_mul(*ps) -> np.ndarray:
    """The product of polynomials given by their coefficients (any one ordering)."""
    out = np.array([1.0])
    for p in ps:
        out = np.convolve(out, p)
    return out


def _matched_poly(roots: np.ndarray, t_s: float, n_inf: int = 0) -> np.ndarray:
    """``prod (1 - e^{rT} w) (1 + w)^n_inf``: roots mapped, infinite ones to z = -1."""
    c = np.real(np.poly(np.exp(np.asarray(roots, dtype=complex) * t_s))) if len(roots) else [1.0]
    return poly_mul(np.asarray(c, dtype=float), *([np.array([1.0, 1.0])] * n_inf))


def _bilinear(s_poly: np.ndarray, c: float, n: int) -> np.ndarray:
    """``(1 + w)^n p(s)`` at ``s = c (1 - w)/(1 + w)``; ``s_poly`` highest power first."""
    out = np.zeros(n + 1)
    for k, pk in enumerate(np.asarray(s_poly, dtype=float)[::-1]):
        term = pk * c**k * poly_mul(*([np.array([1.0, -1.0])] * k
                                      + [np.array([1.0, 1.0])] * (n - k)))
        out[: len(term)] += term
    return out


def _prewarp(roots: np.ndarray, t_s: float) -> tuple[float, str]:
    """``c`` of the bilinear map prewarped at the natural frequency of ``prod(s - r)``
    (``sqrt(r1 r2)`` of a pair, ``|r|`` of one root), and a note; plain Tustin if none."""
    prod = np.real(np.prod(roots)) if len(roots) else 0.0
    w0 = np.sqrt(prod) if len(roots) == 2 and prod > 0 else float(np.abs(roots).max(initial=0))
    if w0 * t_s >= 0.999 * np.pi:
        return 2.0 / t_s, f"{w0 / TWO_PI:.4g} Hz is above the Nyquist frequency: plain Tustin"
    return (w0 / np.tan(w0 * t_s / 2) if w0 > 0 else 2.0 / t_s), ""


# --------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------

def _pid_poly(cd: float, cp: float, ci: float, impl: Implementation,
              fir: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``cd s F + cp + ci/s`` -> (num, den) in w; F the rate-path FIR (or 1)."""
    t = impl.sample_s
    if impl.derivative == "backward":
        g, beta = cd / t, 0.0
    else:
        wd = TWO_PI * impl.derivative_pole_hz
        if impl.method == "matched":
            beta = np.exp(-wd * t)
            g = cd * (1 - beta) / t  # slope matched: D -> cd s at low frequency
        else:
            c = wd / np.tan(wd * t / 2)
            beta, g = (c - wd) / (c + wd), cd * wd * c / (c + wd)
    dd = np.array([1.0, -beta])
    d_num = g * poly_mul([1.0, -1.0], fir if fir is not None else [1.0])  # D = d_num / dd
    if ci == 0.0:
        return _sum(cp * dd, d_num), dd
    i_num = ci * t * (np.array([1.0]) if impl.method == "matched" else np.array([0.5, 0.5]))
    den = poly_mul([1.0, -1.0], dd)
    num = _sum(cp * den, poly_mul(i_num, dd), poly_mul(d_num, [1.0, -1.0]))
    return num, den


def _sum(*ps) -> np.ndarray:
    n = max(len(p) for p in ps)
    return np.sum([np.concatenate([p, np.zeros(n - len(p))]) for p in ps], axis=0)


def _match_gain(zs, ps, k, num, den, t_s) -> float:
    """g with ``g num/den`` = H_c at DC (signed), or in magnitude at w_m if DC is a root."""
    roots = np.concatenate([zs, ps])
    if not np.any(np.abs(roots) < 1e-9):
        hc = k * np.prod(-zs) / np.prod(-ps)
        return float(np.real(hc / (np.sum(num) / np.sum(den))))
    nz = np.abs(roots[np.abs(roots) >= 1e-9])
    wm = min(np.exp(np.mean(np.log(nz))) if len(nz) else 1.0, 0.5 * np.pi / t_s)
    s0, w0 = 1j * wm, np.exp(-1j * wm * t_s)
    hc = k * np.prod(s0 - zs) / np.prod(s0 - ps)
    hd = _pval(num, w0) / _pval(den, w0)
    return float(abs(hc) / abs(hd) * np.sign(np.real(hc * np.conj(hd))))


def _root_section(zs, ps, k: float, impl: Implementation, label: str, kind: str,
                  axis_w: float | None = None) -> tuple[tuple, str]:
    """One section from s-roots (<= 2 poles; zeros <= 2), ``k prod(s-z)/prod(s-p)``."""
    t = impl.sample_s
    zs, ps = np.asarray(zs, dtype=complex), np.asarray(ps, dtype=complex)
    note = ""
    if len(ps) == 0:  # zeros only (ideal differentiators): differencing poles at z = 0
        num = np.array([1.0])
        for r in zs[zs.imag >= -1e-12 * (1 + np.abs(zs))]:  # one per conjugate pair
            pair = np.array([r, np.conj(r)]) if r.imag > 1e-12 * (1 + abs(r)) else np.array([r])
            f = _matched_poly(pair, t)
            dc = np.real(np.prod(-pair))  # DC gain matched; (1 - w)/T for a zero at s = 0
            num = poly_mul(num, f / t if abs(r) < 1e-12 else f * dc / np.sum(f))
        return (k * _pad3(num), np.array([1.0, 0.0, 0.0]), label, kind), note
    exact = None if axis_w is None else np.array([1.0, -2 * np.cos(axis_w * t), 1.0])
    if impl.method == "matched":
        num = _matched_poly(zs, t, max(len(ps) - len(zs), 0))
        den = _matched_poly(ps, t) if exact is None else exact
        g = _match_gain(zs, ps, k, num, den, t)
    else:
        (cz, nz), (cp, note) = _prewarp(zs, t), _prewarp(ps, t)
        n, note = max(len(zs), len(ps)), note or nz
        num = _bilinear(np.real(np.atleast_1d(np.poly(zs))), cz, n)
        den = _bilinear(np.real(np.atleast_1d(np.poly(ps))), cp, n)
        g, den = k / den[0], den / den[0] if exact is None else exact
    return (g * _pad3(num), _pad3(den), label, kind), note


def _groups(roots: np.ndarray) -> list[np.ndarray]:
    """Conjugate pairs, then the real roots two by two (ascending), a lone real last."""
    roots = np.asarray(roots, dtype=complex)
    tol = 1e-9 * (1 + np.abs(roots))
    out = [np.array([r, np.conj(r)]) for r in roots[roots.imag > tol]]
    real = np.sort(roots[np.abs(roots.imag) <= tol].real)
    out += [real[i:i + 2].astype(complex) for i in range(0, len(real), 2)]
    return out


def _zpk_sections(b: ZpkBlock, impl: Implementation) -> tuple[list, list[str]]:
    z, p, k = b.zpk()
    notes = []
    small = np.abs(p) <= 1e-9
    integ = [p[i:i + 1] for i in np.nonzero(small)[0]]
    rest = p[~small]
    axis = rest[(np.abs(rest.real) <= 1e-12 * np.abs(rest)) & (rest.imag > 0)]
    other = rest[np.abs(rest.real) > 1e-12 * np.abs(rest)]
    excess = len(z) - len(p)
    if excess > 0:
        notes.append(f"K(s) is improper ({len(z)} zeros, {len(p)} poles: an ideal derivative); "
                     f"realized with a {impl.derivative} difference")
    pgroups = sorted([("integrator", g) for g in integ]
                     + [("dipole", np.array([q, np.conj(q)])) for q in axis]
                     + [("section", g) for g in _groups(other)], key=lambda x: np.abs(x[1]).max())
    units = [u for g in _groups(z) for u in ([g] if len(g) == 1 or g[0].imag != 0 else
                                              [g[:1], g[1:]])]
    out, n_dip, n_sec = [], 0, 0
    for kind, pg in pgroups:
        cap = len(pg) + (max(excess, 0) if kind == "integrator" else 0)
        if kind == "integrator":
            excess, cap = 0, min(cap, 2)
        zs: list[complex] = []
        while units:
            fit = [i for i, u in enumerate(units) if len(u) <= cap - len(zs)]
            if not fit:
                break
            i = min(fit, key=lambda i: abs(np.abs(units[i]).max() - np.abs(pg).max()))
            zs += list(units.pop(i))
        zs = np.array(zs, dtype=complex)
        if kind == "integrator":
            c2, c1, c0 = np.concatenate([np.zeros(3 - len(zs)), np.real(np.poly(zs))])[-3:]
            num, den = _pid_poly(c2, c1, c0, impl)
            out.append((_pad3(num), _pad3(den), f"{b.label}.integrator", "pid"))
            continue
        n_dip, n_sec = n_dip + (kind == "dipole"), n_sec + (kind != "dipole")
        label = f"{b.label}.dipole{n_dip}" if kind == "dipole" else f"{b.label}.s{n_sec}"
        sec, note = _root_section(zs, pg, 1.0, impl, label, kind,
                                  abs(pg[0].imag) if kind == "dipole" else None)
        out.append(sec)
        notes += [f"{label}: {note}"] if note else []
    for u in units:  # zeros left over: differencing sections (poles at z = 0)
        sec, _ = _root_section(u, [], 1.0, impl, f"{b.label}.difference", "difference")
        out.append(sec)
    if out:
        out[0] = (out[0][0] * k,) + out[0][1:]
    return out, notes


def _block_sections(b, impl: Implementation) -> tuple[list, list[str]]:
    if isinstance(b, ZpkBlock):
        return _zpk_sections(b, impl)
    v, lab = b.values, b.label or b.kind
    if b.kind in ("pid", "pid_fir"):
        kp, ki, kd = v["kp"], v["ki"], v["kd"]
        fir = None
        notes = [f"{lab}: Kp (1 + Ki/s + Kd s) is improper (2 zeros, 1 pole: an ideal "
                 f"derivative); derivative realized with a {impl.derivative} difference"]
        if b.kind == "pid_fir":
            a = v["fir_a"]
            fir = np.array([a, 1 - 2 * a, a])
            notes.append(f"{lab}: the rate-path FIR [a, 1-2a, a] is exact in z "
                         "(its Pade form serves only the continuous analysis)")
        num, den = _pid_poly(kp * kd, kp, kp * ki, impl, fir)
        if len(num) <= 3:
            return [(_pad3(num), _pad3(den), lab, "pid")], notes
        # degree-4 numerator: the zero nearest z = 1 and its partner stay with the integrator
        r = np.roots(num)  # roots in z of z^4 num(1/z)
        i0 = int(np.argmin(np.abs(r - 1)))
        part = np.abs(r - np.conj(r[i0])) if abs(r[i0].imag) > 1e-12 else (
            np.abs(r - 1) + np.where(np.abs(r.imag) > 1e-12, np.inf, 0))
        part[i0] = np.inf
        first, second = r[[i0, int(np.argmin(part))]], np.delete(r, [i0, int(np.argmin(part))])
        n1, n2 = np.real(np.poly(first)), np.real(np.poly(second))
        return [(num[0] * _pad3(n1), _pad3(den), lab, "pid"),
                (_pad3(n2), np.array([1.0, 0.0, 0.0]), f"{lab}.fir", "fir")], notes
    z, p, k = b.zpk()
    axis_w = TWO_PI * v["f_pole_hz"] if b.kind == "dipole" else None
    sec, note = _root_section(z, p, k, impl, lab, b.kind, axis_w)
    return [sec], [f"{lab}: {note}"] if note else []


def realize(controller: Controller, impl: Implementation = Implementation()) -> Realization:
    """K(z) of ``controller`` at ``impl.sample_s``: per block, per second-order section."""
    raw, notes = [], []
    for b in controller.blocks:
        secs, nts = _block_sections(b, impl)
        raw += secs
        notes += nts
    notes.append("matched pole-zero: roots e^{sT}, zeros at infinity at z = -1, DC gain matched;"
                  " integrator Ki T z/(z-1)" if impl.method == "matched" else
                  "tustin, prewarped per section factor at its own natural frequency; "
                  "integrator Ki T/2 (z+1)/(z-1); the derivative never by Tustin")
    # gain folded into the first section: every other section has unit DC gain (or b0 = 1)
    gain = 1.0
    for i in range(1, len(raw)):
        b, a = raw[i][0], raw[i][1]
        sa = np.sum(a)
        scale = np.sum(b) / sa if abs(sa) > 1e-12 and abs(np.sum(b)) > 1e-12 else (
            b[np.nonzero(b)[0][0]] if np.any(b) else 1.0)
        raw[i] = (b / scale,) + raw[i][1:]
        gain *= scale
    raw = raw or [(np.array([1.0, 0, 0]), np.array([1.0, 0, 0]), "gain", "gain")]
    raw[0] = (raw[0][0] * gain,) + raw[0][1:]
    rnd = WORDS[impl.word]
    secs = tuple(Section(tuple(float(rnd(x / a[0])) for x in b),
                         (1.0,) + tuple(float(rnd(x / a[0])) for x in a[1:]), label, kind)
                 for b, a, label, kind in raw)
    return Realization(impl.sample_s, secs, impl, tuple(notes))
