"""Figures in the manner of the paper's Figs. 3-9.  Data in, PNG out; no solving."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402

from hsttune.judge.analysis import TimeResponse  # noqa: E402
from hsttune.judge.analysis import Metrics  # noqa: E402
from hsttune.judge.front import Front, xy_of  # noqa: E402
from hsttune.spec.sweeps import Sweep  # noqa: E402
from hsttune.model.scenario import DISTURBANCE_HZ, RAD_TO_ARCSEC  # noqa: E402

STYLES = {"original": dict(color="k", ls=":", lw=1.2)}


def _style(name: str, i: int) -> dict:
    return STYLES.get(name, dict(color=f"C{i}", lw=1.2))


# Subplot margins (left, bottom, right, top) that ``tight_layout`` computes for a figure
# whose axis limits, so tick labels, are fixed: the HST figures' (measured).  Laying them
# out by ``tight_layout`` renders the text twice: 0.69 -> 0.44 s for the Bode figure,
# 0.54 -> 0.38 s for the disturbance one, 0.40 -> 0.25 s for the Nichols chart.  A figure
# with autoscaled limits (another plant's) is laid out by ``tight_layout``.
FIXED_MARGINS = {"bode_loop": (0.1066, 0.1524, 0.9607, 0.9092),
                 "disturbance_response": (0.1194, 0.1524, 0.9607, 0.9092),
                 "nichols": (0.1244, 0.117, 0.975, 0.9273)}


def _layout(fig, name: str | None) -> None:
    """``FIXED_MARGINS[name]``, or ``tight_layout`` when ``name`` is None."""
    if name is None:
        fig.tight_layout()
    else:
        left, bottom, right, top = FIXED_MARGINS[name]
        fig.subplots_adjust(left=left, bottom=bottom, right=right, top=top)


def bode_loop(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path,
              title: str = "Loop gain |L(j2πf)|", band_hz=(10, 16), xlim=(1e-2, 1e2),
              ylim=(-80, 120)) -> None:
    """Bode magnitude of L per design (Figs. 3, 4, 7)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (name, (f, lval)) in enumerate(curves.items()):
        ax.semilogx(f, 20 * np.log10(np.abs(lval)), label=name, **_style(name, i))
    ax.axhline(0, color="0.5", lw=0.8)
    if band_hz is not None:
        ax.axvspan(*band_hz, color="0.9", zorder=0, label="telescope modes 10-16 Hz")
    ax.set(xlabel="frequency (Hz)", ylabel="|L| (dB)", title=title, xlim=xlim, ylim=ylim)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    _layout(fig, "bode_loop" if ylim is not None else None)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def disturbance_response(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path,
                         lines_hz=DISTURBANCE_HZ, scale: float = RAD_TO_ARCSEC,
                         ylabel: str = "|θ/d| (dB re 1 arcsec/(N·m))",
                         title: str = "Disturbance to attitude", xlim=(1e-2, 1e2),
                         ylim=(-120, 20)) -> None:
    """Closed-loop |theta/d| against the original (dotted) (Figs. 5, 8)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (name, (f, td)) in enumerate(curves.items()):
        with np.errstate(divide="ignore"):
            ax.semilogx(f, 20 * np.log10(np.abs(td) * scale), label=name, **_style(name, i))
    for fd in lines_hz:
        ax.axvline(fd, color="0.6", lw=0.8, ls="--")
    ax.set(xlabel="frequency (Hz)", ylabel=ylabel, title=title, xlim=xlim, ylim=ylim)
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=8)
    _layout(fig, "disturbance_response" if ylim is not None else None)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def time_responses(trs: dict[str, TimeResponse], path: Path, t_max_s: float = 60.0,
                   labels=("θ (arcsec)", "u (N·m)", "Response to d(t) of eq. (9)"),
                   band: float | None = 0.007) -> None:
    """Pointing error and wheel torque for eq. (9) (Figs. 6, 9); ``labels`` and the
    +-``band`` lines for another scenario."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for i, (name, tr) in enumerate(trs.items()):
        sel = tr.t_s <= t_max_s
        a1.plot(tr.t_s[sel], tr.theta_arcsec[sel], label=name, **_style(name, i))
        a2.plot(tr.t_s[sel], tr.torque_nm[sel], label=name, **_style(name, i))
    for y in ((band, -band) if band is not None else ()):
        a1.axhline(y, color="r", lw=0.6, ls="--")
    a1.set(ylabel=labels[0], title=labels[2])
    a2.set(xlabel="time (s)", ylabel=labels[1])
    for ax in (a1, a2):
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def nichols(curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path,
            exclusion: tuple[float, float] | None = None) -> None:
    """Nichols view near (-180 deg, 0 dB); optional exclusion ellipse (PM deg, GM dB)."""
    fig, ax = plt.subplots(figsize=(6, 5))
    for i, (name, (f, lval)) in enumerate(curves.items()):
        ph = np.degrees(np.angle(lval))
        ph = np.where(ph > 0, ph - 360, ph)  # show phase in (-360, 0]
        mag = 20 * np.log10(np.abs(lval))
        brk = np.abs(np.diff(ph)) > 180
        ph = np.insert(ph, np.nonzero(brk)[0] + 1, np.nan)
        mag = np.insert(mag, np.nonzero(brk)[0] + 1, np.nan)
        ax.plot(ph, mag, label=name, **_style(name, i))
    if exclusion is not None:
        pm, gm = exclusion
        th = np.linspace(0, 2 * np.pi, 200)
        ax.fill(-180 + pm * np.cos(th), gm * np.sin(th), color="r", alpha=0.15,
                label=f"excluded: PM<{pm:g}°, GM<{gm:g} dB")
    ax.plot([-180], [0], "r+", ms=12)
    ax.set(xlabel="phase (deg)", ylabel="|L| (dB)", xlim=(-300, -60), ylim=(-25, 25),
           title="Nichols chart near the critical point")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    _layout(fig, "nichols")
    fig.savefig(path, dpi=120)
    plt.close(fig)


PUB_STYLE = {"classical": {"marker": "*", "s": 180, "color": "C3",
                           "label": "published classical (eqs. 7-8)"},
             "hinf": {"marker": "D", "s": 70, "color": "C1", "label": "published H∞ (eqs. 14-16)"}}


def plot_front(path: Path, fr: Front, pubs: dict[str, Metrics]) -> None:
    """The front in the (x, y) plane, dominated points greyed, published designs marked."""
    sw, front = fr.sweep, fr.front()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    if front:
        xy = np.array([xy_of(sw, s.result.validation.metrics, s.value) for s in front])
        v = np.array([s.value for s in front])
        ax.plot(xy[:, 0], xy[:, 1], color="C0", lw=1, zorder=2)
        norm = LogNorm() if v.min() > 0 and v.max() > 20 * v.min() else None
        sc = ax.scatter(xy[:, 0], xy[:, 1], c=v, cmap="viridis", norm=norm, s=36, zorder=3,
                        edgecolors="k", linewidths=0.4,
                        label=f"front: {len(front)} validated, non-dominated")
        fig.colorbar(sc, ax=ax, label=f"swept bound {sw.bound}")
        k = xy[fr.knee]
        ax.scatter(*k, s=220, facecolors="none", edgecolors="C3", lw=1.5, zorder=4,
                   label=f"knee: {sw.bound} = {front[fr.knee].value:.4g}")
    dom = fr.dominated()
    if dom:
        d = np.array([xy_of(sw, s.result.validation.metrics, s.value) for s in dom])
        ax.scatter(d[:, 0], d[:, 1], marker="x", color="0.6", zorder=2,
                   label=f"dominated, removed ({len(dom)})")
    for n, m in pubs.items():
        px, py = xy_of(sw, m)
        if np.isfinite(px) and np.isfinite(py):
            ax.scatter(px, py, zorder=5, edgecolors="k", linewidths=0.5, **PUB_STYLE[n])
    corner = ("lower" if sw.y.better == "lower" else "upper") + " " + \
             ("left" if sw.x.better == "lower" else "right")
    ax.set(xlabel=f"{sw.x.label}, {sw.x.better} is better",
           ylabel=f"{sw.y.label}, {sw.y.better} is better", title=sw.title)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8, title=f"better: toward the {corner}", title_fontsize=8,
              loc="best", framealpha=0.9)
    _better_arrow(ax, sw)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _better_arrow(ax, sw: Sweep) -> None:
    """An arrow in the axes' corner pointing to the better side."""
    dx = -1 if sw.x.better == "lower" else 1
    dy = -1 if sw.y.better == "lower" else 1
    cx, cy = 0.5 - 0.38 * dx, 0.5 - 0.38 * dy  # start from the worse corner
    ax.annotate("better", xy=(cx + 0.1 * dx, cy + 0.1 * dy), xytext=(cx, cy),
                xycoords="axes fraction", textcoords="axes fraction", ha="center",
                va="center", fontsize=8, color="0.3",
                arrowprops={"arrowstyle": "->", "color": "0.3"})
