"""A vectorized approximate screen of many members of an uncertainty set.

:func:`screen_slacks` estimates, for every member at once, the slack of each hard
robust requirement that :func:`hsttune.judge.robust.member_verdicts` judges
exactly, in the same units (margins in the verdict's own deg-or-dB choice,
roll-off, attenuation, low-frequency gain in dB).  It is meant to choose which
members get the exact judge, never to replace it.

How (numpy over a members x frequencies array, in chunks of members):

* one shared frequency grid: ``n_base`` log points over the plant's range, plus
  clusters at the controller's lightly damped roots (shared, the controller is
  the same for every member), the controller's axis poles removed;
* per member: a tan-spaced cluster of ``n_mode`` points at each of its modes
  (``f_i (1 + zeta_i tan phi)``, as :func:`hsttune.model.grids.cluster`) and the
  two edges of its followed roll-off band; the row is sorted;
* ``L = K D Gn`` with ``K D`` computed once on the shared grid, ``Gn`` summed mode by
  mode over the whole (members x points) array;
* gain crossings by sign change of ``log|L|`` and linear interpolation (phase
  interpolated along the shorter arc), phase crossings by sign change of
  ``Im L`` with ``Re L < 0`` at both ends (a jump of more than 90 deg between
  the two points, i.e. through an axis pole, is not a crossing), ``|L|``
  interpolated in log; no root refinement;
* roll-off: the largest ``|L|`` on the member's points inside its followed band,
  refined by a parabola in dB through the best point and its neighbours;
* attenuation: the exact judge's own band grid (201 points on +-rel_band, axis
  poles dropped), ``|theta/d|_ref / |theta/d| = |1 + L| / |1 + L_ref|`` (the
  member's plant cancels), the worst point: the same definition, no
  approximation beyond rounding;
* low-frequency gain: ``|L(j 2 pi f)|`` at the one frequency, exact;
* stability (``stability=True``): the closed-loop poles of every member by one
  batched ``numpy.linalg.eigvals`` on the stacked closed-loop matrices (the
  compensator's realization shared); an unstable member gets ``-inf`` in every
  column, as :attr:`MemberResult.worst` does.

Not modelled: the plant's transmission zeros (the exact grid clusters at them;
here only the modes' clusters cover the antiresonances next to each mode),
root refinement of crossings and peaks, the torque requirement (the search does
not simulate), non-modal sets (``variants``), and requirements other than the
four kinds above (their column is NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsttune.judge.verdicts import gm_slack, pm_binds
from hsttune.model.blocks import Controller
from hsttune.model.designs import published
from hsttune.model.grids import Resonance, band_grid_hz, drop_axis_poles, frequency_grid_hz
from hsttune.model.loop import Loop
from hsttune.model.plant import delay_model, lightly_damped, modal_response
from hsttune.model.uncertainty import Member, UncertaintySet, follow_band
from hsttune.spec.specfile import Spec

KINDS = ("margins", "rolloff", "attenuation", "low_frequency_gain")


@dataclass(frozen=True)
class MemberModes:
    """The modal parameters of many members, one row each: frequencies (Hz), modal gains,
    damping ratios, and the loop gain."""

    f: np.ndarray
    k: np.ndarray
    z: np.ndarray
    lg: np.ndarray

    @staticmethod
    def of(plants: list) -> MemberModes:
        return MemberModes(np.array([p.f_modes_hz for p in plants]),
                           np.array([p.gains for p in plants]),
                           np.array([p.zeta_modes for p in plants]),
                           np.array([p.loop_gain for p in plants]))

    def gn(self, s: np.ndarray, rigid: bool) -> np.ndarray:
        """Gn of each member (rows) at its own ``s`` (members x points): the plant's own
        formula (:func:`hsttune.model.plant.modal_response`), batched."""
        return modal_response(s, 2 * np.pi * self.f[:, None, :], self.k[:, None, :],
                              self.z[:, None, :], rigid, self.lg[:, None])


def _shared_grid(controller: Controller, n_base: int, n_res: int, lo: float, hi: float):
    zk, pk, _ = controller.zpk()
    res = [Resonance(f, zeta) for f, zeta in lightly_damped(np.concatenate([zk, pk]))]
    f = frequency_grid_hz(lo, hi, n_base, res, n_res)
    return drop_axis_poles(controller, f)


def _interp_phase(l0: np.ndarray, l1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """arg L between two points, linear along the shorter arc (rad, wrapped)."""
    a0 = np.angle(l0)
    d = np.angle(l1 / l0)
    a = a0 + t * d
    return np.angle(np.exp(1j * a)), d


def _margins(r, f: np.ndarray, lv: np.ndarray):
    """The verdict's margins slack from the grid (its own rules, :func:`gm_slack` and
    :func:`pm_binds`): PM - pm_deg (deg) or GM - gm (dB); also the PM slack and the GM
    slack apart."""
    m = len(f)
    logm = np.log(np.abs(lv))
    g0, g1 = logm[:, :-1], logm[:, 1:]
    with np.errstate(all="ignore"):
        # gain crossings: only the sign-change intervals are interpolated
        ri, ci = np.nonzero((np.sign(g0) * np.sign(g1)) < 0)
        t = g0[ri, ci] / (g0[ri, ci] - g1[ri, ci])
        ph, _ = _interp_phase(lv[ri, ci], lv[ri, ci + 1], t)
        pm_min = np.full(m, np.inf)
        np.minimum.at(pm_min, ri, 180.0 - np.abs(np.degrees(ph)))
        # phase crossings (negative real axis)
        im0, im1 = lv.imag[:, :-1], lv.imag[:, 1:]
        pc = (np.sign(im0) * np.sign(im1) < 0) & (lv.real[:, :-1] < 0) & (lv.real[:, 1:] < 0)
        ri, ci = np.nonzero(pc)
        tp = im0[ri, ci] / (im0[ri, ci] - im1[ri, ci])
        _, dph = _interp_phase(lv[ri, ci], lv[ri, ci + 1], tp)
        keep = np.abs(dph) < np.pi / 2  # not through an axis pole
        gdb = -20.0 / np.log(10) * (g0[ri, ci] + tp * (g1[ri, ci] - g0[ri, ci]))
        gms = gm_slack(r, gdb)
        gm_min = np.full(m, np.inf)
        np.minimum.at(gm_min, ri[keep], gms[keep])
    pm_sl = pm_min - r.pm_deg
    return np.where(pm_binds(r, pm_sl, gm_min), pm_sl, gm_min), pm_sl, gm_min


def _rolloff(r, f: np.ndarray, lv: np.ndarray, bands: np.ndarray) -> np.ndarray:
    db = 20 * np.log10(np.abs(lv))
    inside = (f >= bands[:, :1] * (1 - 1e-12)) & (f <= bands[:, 1:] * (1 + 1e-12))
    m = np.where(inside, db, -np.inf)
    i = np.argmax(m, axis=1)
    rows = np.arange(len(f))
    best = m[rows, i]
    # parabola in dB vs log f through the best point and its neighbours (inside only)
    im, ip = np.clip(i - 1, 0, f.shape[1] - 1), np.clip(i + 1, 0, f.shape[1] - 1)
    ok = inside[rows, im] & inside[rows, ip] & (im != i) & (ip != i)
    x0, x1, x2 = np.log(f[rows, im]), np.log(f[rows, i]), np.log(f[rows, ip])
    y0, y1, y2 = m[rows, im], best, m[rows, ip]
    with np.errstate(all="ignore"):
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / den
        c = y1 - a * x1**2 - b * x1
        xv = np.clip(-b / (2 * a), np.minimum(x0, x2), np.maximum(x0, x2))
        yv = a * xv**2 + b * xv + c
    ok &= np.isfinite(yv) & (a < 0)
    peak = np.where(ok, np.maximum(best, yv), best)
    return -peak - r.min_db


def _attenuation(r, controller: Controller, delay, ref: Controller, mm: MemberModes,
                 rigid: bool) -> np.ndarray:
    worst = np.full(len(mm.f), np.inf)
    for fd in r.f_hz:
        fb = drop_axis_poles(controller, band_grid_hz(fd, r.rel_band, 201))
        s = 2j * np.pi * fb
        dd = delay.response(s)
        kd, kr = controller.response(s) * dd, ref.response(s) * dd
        g = mm.gn(np.broadcast_to(s, (len(mm.f), len(s))), rigid)
        att = 20 * np.log10(np.abs(1 + kd * g) / np.abs(1 + kr * g))
        worst = np.minimum(worst, att.min(axis=1) - r.min_db)
    return worst


def _stable(controller: Controller, delay, plants: list) -> np.ndarray:
    """Closed-loop stability of every member: its exact poles (the loop's own state
    matrix, :meth:`hsttune.model.loop.Loop.closed_loop_a`), one batched ``eigvals``."""
    comp = Loop(controller, plants[0], delay).compensator_ss()  # plant-free
    a = np.array([Loop.closed_loop_a(p.ss_normalized(), comp) for p in plants])
    return np.linalg.eigvals(a).real.max(axis=1) < 0


def screen_slacks(spec: Spec, controller: Controller, uset: UncertaintySet,
                  members: list[Member], reqs: list, n_base: int = 2000, n_res: int = 41,
                  n_mode: int = 21, stability: bool = True, chunk: int = 128,
                  detail: dict | None = None) -> np.ndarray:
    """Estimated slack of each member (rows) per requirement of ``reqs`` (columns: the
    hard robust requirements as they apply to the nominal model,
    :func:`hsttune.judge.robust.member_requirements`; each member's roll-off band follows
    its own modes); NaN for a kind the screen does not estimate (``KINDS``).

    ``detail`` (a dict), when given, receives per margins requirement the PM slack
    (deg) and the GM slack (dB) separately, ``"<name>.pm"`` and ``"<name>.gm"``."""
    p0 = uset.nominal_plant
    delay = delay_model(spec.delay)
    ref = published("original")
    lo, hi = p0.f_range_hz
    fs = _shared_grid(controller, n_base, n_res, lo, hi)
    ss = 2j * np.pi * fs
    kd_s = controller.response(ss) * delay.response(ss)
    out = np.full((len(members), len(reqs)), np.nan)
    rolloffs = [r for r in reqs if r.kind == "rolloff"]
    for c0 in range(0, len(members), chunk):
        mem = members[c0:c0 + chunk]
        ps = [uset.plant(q) for q in mem]
        mm = MemberModes.of(ps)
        f, z = mm.f, mm.z
        m = len(mem)
        # per-member points: a cluster at each mode, the followed bands' edges
        phi = np.linspace(-1.0, 1.0, n_mode) * np.arctan(6.0)
        zz = np.maximum(z, 0.004 / 6.0)
        pts = (f[:, :, None] * (1 + zz[:, :, None] * np.tan(phi))).reshape(m, -1)
        bands = {}
        edges = []
        for r in rolloffs:
            b = np.array([follow_band(r.band_hz, p0, p) for p in ps])
            bands[r.name] = b
            edges.append(b)
        if edges:
            pts = np.concatenate([pts] + edges, axis=1)
        pts = np.clip(pts, lo, hi)
        sp = 2j * np.pi * pts
        kd_p = controller.response(sp) * delay.response(sp)
        fall = np.concatenate([np.broadcast_to(fs, (m, len(fs))), pts], axis=1)
        kall = np.concatenate([np.broadcast_to(kd_s, (m, len(fs))), kd_p], axis=1)
        order = np.argsort(fall, axis=1, kind="stable")
        fall = np.take_along_axis(fall, order, axis=1)
        kall = np.take_along_axis(kall, order, axis=1)
        with np.errstate(all="ignore"):
            lv = kall * mm.gn(2j * np.pi * fall, p0.rigid)
        for j, r in enumerate(reqs):
            if r.kind == "margins":
                out[c0:c0 + m, j], pm_sl, gm_sl = _margins(r, fall, lv)
                if detail is not None:
                    detail.setdefault(f"{r.name}.pm", []).append(pm_sl)
                    detail.setdefault(f"{r.name}.gm", []).append(gm_sl)
            elif r.kind == "rolloff":
                out[c0:c0 + m, j] = _rolloff(r, fall, lv, bands[r.name])
            elif r.kind == "attenuation":
                out[c0:c0 + m, j] = _attenuation(r, controller, delay, ref, mm, p0.rigid)
            elif r.kind == "low_frequency_gain":
                s1 = np.array([2j * np.pi * r.f_hz])
                l1 = (controller.response(s1) * delay.response(s1))[None, :] * mm.gn(
                    np.broadcast_to(s1, (m, 1)), p0.rigid)
                out[c0:c0 + m, j] = 20 * np.log10(np.abs(l1[:, 0])) - r.min_db
        if stability:
            st = _stable(controller, delay, ps)
            out[c0:c0 + m][~st] = -np.inf
    if detail is not None:
        for key in list(detail):
            if isinstance(detail[key], list):
                detail[key] = np.concatenate(detail[key])
    return out
