"""Figures of :class:`fopidlab.analysis.loop_analysis.AnalysisResult`: Bode, Nyquist with the -1/N(X)
locus and the predicted cycles, the step response (y, r; u, v), the step and input-disturbance responses
(y; u, v) and the zero-input response beside the prediction.

matplotlib is imported when a figure is drawn (it is slow to import and the analysis itself needs none).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from fopidlab.analysis.phase import display_phase
from fopidlab.io import save_figure

__all__ = ["write_figures"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(w_range: tuple[float, float], n: int = 4000) -> np.ndarray:
    return np.geomspace(w_range[0], w_range[1], n)


def _bode(res: Any, path: Path) -> None:
    # display_phase: the dead time's lag folded beyond a turn (not -9000 deg)
    plt = _plt()
    delay = float(res.data["loop"]["plant"]["delay"])
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (v, m) in enumerate(zip(res.variants, res.margins, strict=True)):
        col = colors[i % len(colors)]
        w = _grid(v.w_range)
        z = np.asarray(v.L(w), dtype=complex)
        ls = "-" if i == 0 else "--"
        a1.semilogx(w, 20 * np.log10(np.abs(z)), ls, color=col, label=v.name)
        a2.semilogx(w, display_phase(w, z, delay), ls, color=col)
        # one call per kind: a dead-time loop has thousands of crossings (one plot call each took minutes)
        if m.gain_crossings:
            a1.plot([g.w for g in m.gain_crossings], [0.0] * len(m.gain_crossings), "o", color=col, ms=5)
        if m.phase_crossings:
            a1.plot([p.w for p in m.phase_crossings], [-p.gain_margin_db for p in m.phase_crossings], "s",
                    color=col, mfc="none", ms=5, ls="none")  # fmt: skip
        pm, gm = m.phase_margin, m.gain_margin
        txt = [f"{v.name}:"]
        txt.append(f"PM {pm.phase_margin_deg:.3g}° at {pm.w:.3g}" if pm else "no gain crossover")
        txt.append(f"GM {gm.gain_margin_db:.3g} dB at {gm.w:.3g}" if gm else "no phase crossover")
        a1.text(0.01, 0.04 + 0.08 * i, "  ".join(txt), transform=a1.transAxes, fontsize=8, color=col)
    a1.axhline(0, color="k", lw=0.6)
    a1.set_ylabel("|L(jω)| [dB]")
    a1.legend(loc="upper right", fontsize=8)
    a2.set_ylabel("arg L(jω) [deg]")
    a2.set_xlabel("ω [rad/s]")
    a1.set_title(f"{res.name}: loop gain without the nonlinearities (o gain, □ phase crossings)", fontsize=10)
    for ax in (a1, a2):
        ax.grid(True, which="both", alpha=0.3)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _nyquist_panel(ax, res: Any, r: float, title: str, colors: list[str]) -> None:
    for i, v in enumerate(res.variants):
        col = colors[i % len(colors)]
        z = np.asarray(v.L(_grid(v.w_range, 20000)), dtype=complex)
        ax.plot(z.real, z.imag, "-" if i == 0 else "--", color=col, label=f"L(jω) [{v.name}]")
        for k, c in enumerate(res.cycles.get(v.name, [])):
            if max(abs(c.point.real), abs(c.point.imag)) > r:
                continue
            ax.plot(c.point.real, c.point.imag, "o", color=col, mfc=col if c.stable else "none", ms=8)
            ax.annotate(
                f"X={c.X:.4g}, ω={c.w:.4g}" + ("" if c.stable else " (unstable)"),
                (c.point.real, c.point.imag),
                textcoords="offset points",
                xytext=(6, 6 + 11 * (k % 3) + 33 * i),
                fontsize=7,
                color=col,
            )
    if res.df is not None:
        X = np.geomspace(res.X_range[0], res.X_range[1], 6000)
        N = np.asarray(res.df(X), dtype=complex)
        locus = -1.0 / N[N != 0]
        ax.plot(locus.real, locus.imag, "k:", lw=1.5, label="-1/N(X)")
    ax.plot(-1.0, 0.0, "k+", ms=12, mew=2)
    ax.set_xlim(-r, 0.4 * r)
    ax.set_ylim(-r, 0.4 * r)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title, fontsize=9)


def _nyquist(res: Any, path: Path) -> None:
    """Panels at the scales that matter: around -1 (the margins), around the predicted stable cycles, and
    wide enough for every predicted cycle (each only when its scale differs by more than 1.5x)."""
    plt = _plt()
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    cycles = [c for cs in res.cycles.values() for c in cs]
    stable = [abs(c.point) for c in cycles if c.stable]
    wanted = [(1.6, "around -1")]
    if stable:
        wanted.append((1.5 * max(stable), "around the predicted stable cycles"))
    if cycles:
        wanted.append((1.3 * max(max(abs(c.point.real), abs(c.point.imag)) for c in cycles), "every cycle"))
    panels: list[tuple[float, str]] = []
    for r, what in sorted(wanted):
        if not panels or r > 1.5 * panels[-1][0]:
            panels.append((r, what))
    fig, axs = plt.subplots(1, len(panels), figsize=(7.5 * len(panels), 7), constrained_layout=True)
    axs = np.atleast_1d(axs)
    for ax, (r, what) in zip(axs, panels, strict=True):
        _nyquist_panel(ax, res, r, what, colors)
    v = getattr(res, "verdict", None)
    verdict = f"\nclosed loop (Nyquist): {v.label}" if v is not None else ""
    fig.suptitle(
        f"{res.name}: Nyquist curve, -1/N(X) and the predicted cycles (filled: stable){verdict}", fontsize=9
    )
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _step(res: Any, path: Path) -> None:
    plt = _plt()
    o = res.step
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    t = o.t_rec
    a1.plot(t, np.full_like(t, o.reference), "k--", lw=1, label="r")
    a1.plot(t, o.y_rec[0], lw=1.2, label="y")
    a1.set_ylabel("output")
    a1.legend(loc="best", fontsize=8)
    a1.set_title(f"{res.name}: step response", fontsize=10)
    a2.plot(t, o.u_rec[0], lw=1, label="u (controller output, nonlinearity input)")
    a2.plot(t, o.v_rec[0], lw=1, label="v (plant input)")
    mag = np.abs(np.concatenate([o.u_rec[0], o.v_rec[0]]))
    mag = mag[np.isfinite(mag)]
    typical = float(np.percentile(mag, 99)) if mag.size else 0.0
    if typical > 0.0 and mag.max() > 50.0 * typical:  # a derivative kick: symlog shows both
        a2.set_yscale("symlog", linthresh=typical)
    a2.set_xlabel("t [s]")
    a2.legend(loc="best", fontsize=8)
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _disturbance(res: Any, path: Path) -> None:
    """The step response beside the same step with an input-disturbance step at half the horizon: y and r
    above, u (controller output) and v (plant input) below."""
    plt = _plt()
    info = res.data["disturbance_response"]
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    for o, what, ls in ((res.step, "step", "-"), (res.disturbance, "step + input disturbance", "--")):
        t = o.t_rec
        a1.plot(t, o.y_rec[0], ls, lw=1.2, label=f"y, {what}")
        a2.plot(t, o.u_rec[0], ls, lw=1, label=f"u, {what}")
        a2.plot(t, o.v_rec[0], ls, lw=1, label=f"v, {what}")
    a1.plot(res.step.t_rec, np.full_like(res.step.t_rec, res.step.reference), "k:", lw=1, label="r")
    for ax in (a1, a2):
        ax.axvline(info["at_s"], color="k", lw=0.6, alpha=0.5)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    a1.set_ylabel("output")
    a2.set_ylabel("u, v")
    a2.set_xlabel("t [s]")
    a1.set_title(
        f"{res.name}: step, and an input disturbance d_u = {info['amplitude']:.3g} "
        f"at t = {info['at_s']:.3g} s",
        fontsize=10,
    )
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _zero_input(res: Any, path: Path) -> None:
    plt = _plt()
    o, sim = res.zero_input, res.simulated
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), constrained_layout=True)
    t, u, y = o.t_rec, o.u_rec[0], o.y_rec[0]
    k = max(1, t.size // 40000)
    a1.plot(t[::k], y[::k], lw=0.8, label="y")
    a1.plot(t[::k], u[::k], lw=0.8, label="u (nonlinearity input)")
    a1.set_title(
        f"{res.name}: zero-input response, y(0) = {res.data['simulation']['initial_output']:.4g}", fontsize=10
    )
    # the last periods, with the predicted amplitude of u
    w = sim.frequency if math.isfinite(sim.frequency) else None
    span = 6 * 2 * math.pi / w if w else 0.1 * (t[-1] - t[0])
    m = t >= t[-1] - span
    a2.plot(t[m], u[m], lw=1, label="u, simulated")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    mean = float(np.mean(u[m]))
    for i, (vname, cycles) in enumerate(res.cycles.items()):
        for c in cycles:
            if c.stable:
                col = colors[(i + 2) % len(colors)]
                a2.axhline(mean + c.X, color=col, ls="--", lw=1, label=f"±X predicted [{vname}] = {c.X:.4g}")
                a2.axhline(mean - c.X, color=col, ls="--", lw=1)
    if sim.oscillating:
        a2.set_title(
            f"last periods: first harmonic {sim.amplitude:.4g} at {sim.frequency:.4g} rad/s (settled)",
            fontsize=10,
        )
    else:
        a2.set_title(f"last part: {sim.message or 'no sustained oscillation'}"[:110], fontsize=9)
    a2.set_xlabel("t [s]")
    for ax in (a1, a2):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def write_figures(res: Any, out: Path) -> list[Path]:
    """bode.png and nyquist.png always; step.png, zero_input.png and disturbance.png when those were
    simulated."""
    files = []
    for name, draw, needed in (
        ("bode.png", _bode, True),
        ("nyquist.png", _nyquist, True),
        ("step.png", _step, res.step is not None),
        ("zero_input.png", _zero_input, res.zero_input is not None),
        ("disturbance.png", _disturbance, res.disturbance is not None and res.step is not None),
    ):
        if needed:
            draw(res, out / name)
            files.append(out / name)
    return files
