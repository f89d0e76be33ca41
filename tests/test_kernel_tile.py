"""The kernel's lane tiles (fopidlab/sim/kernel_tile.py, its step generated: kernel_tile_steps.py) against
its plain step, bit for bit.

The kernel takes the tile for a controller of two real modes or more (a PID's two, a FOPID's Oustaloup modes,
and a FOPID's complex pair of derivative modes at mu > 1) on a shared third-order plant behind a dead time
of whole steps with one backlash stage (the DC servo loop of Dakua & Pati, eq. 20-21). The same loop with a
second stage that passes every sample through unchanged -- a saturation at +-1e300, which never clips, so
its clipping indicator stays 0 -- is not tiled: the plain step computes it. Both must give the same bits,
for blocks that are whole tiles and blocks whose last tile overlaps the one before it, with records, events,
a cost clock started late, early stop's compaction and per-candidate plants. The independent computation
here is the plain step of the same kernel.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fopidlab.models.controllers import FOPID, PID
from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import EarlyStop, Excitation, Loop, Signal, SimulationSettings, simulate

REPO = Path(__file__).resolve().parent.parent


def _arrays(out: object) -> dict[str, np.ndarray]:
    return {
        f.name: getattr(out, f.name)
        for f in dataclasses.fields(out)  # type: ignore[arg-type]
        if isinstance(getattr(out, f.name), np.ndarray)
    }


def _loops(derivative_on: str, delay: float, fractional: bool = False) -> tuple[Loop, Loop]:
    c = (FOPID if fractional else PID)(N_F=1000.0, derivative_on=derivative_on)
    tiled = Loop(DcMotorPlant(delay=delay), c, [Backlash(H=0.05, k=1.0)])
    plain = Loop(DcMotorPlant(delay=delay), c, [Backlash(H=0.05, k=1.0), Saturation(limit=1e300)])
    return tiled, plain


def _thetas(rng: np.random.Generator, P: int, fractional: bool) -> np.ndarray:
    if fractional:  # kp, ki, kd, lambda, mu: 22 real Oustaloup modes and more per candidate
        return rng.uniform([0.0, 0.0, 0.0, 0.0, 0.0], [75.0, 75.0, 75.0, 2.0, 2.0], (P, 5))
    return rng.uniform([0.0, 0.0, 0.0], [75.0, 75.0, 75.0], (P, 3))


@pytest.mark.parametrize(
    ("P", "derivative_on", "case", "fractional"),
    [
        (70, "measurement", "step", False),  # 8 tiles and one that overlaps the eighth by 2 lanes
        (7, "error", "step", False),  # a block of fewer than 8 lanes: the plain step for both
        (24, "error", "record", False),  # whole tiles, a full record at every sample
        (40, "measurement", "events", False),  # a reference change at 0.5 s (the costs' clock), d_y
        (64, "error", "stop", False),  # early stop freezes lanes and compacts the block mid-run
        (60, "error", "step", True),  # a FOPID's modes: the plain loop takes the chunked step
        (13, "measurement", "stop", True),  # ... and the plain step
        (90, "error", "plants", False),  # a plant per candidate: gains and dead times (runs of lanes)
        (64, "measurement", "plants", True),
    ],
)
def test_tiled_loop_equals_the_plain_step(P: int, derivative_on: str, case: str, fractional: bool) -> None:
    rng = np.random.default_rng(11)
    thetas = _thetas(rng, P, fractional)
    tiled, plain = _loops(derivative_on, 0.01, fractional)
    s = SimulationSettings(t_final=1.5, record_points=1500 if case == "record" else 150)
    kw: dict[str, object] = {}
    if case == "events":
        kw["excitation"] = Excitation(r=Signal.step(1.0, at=0.5), d_y=Signal.step(-0.2, at=1.1))
    if case == "plants":  # C and the dead time (9 or 10 whole steps: runs of equal ones) per candidate
        gains, delays = rng.uniform(0.8, 1.2, P), rng.integers(9, 11, P) * 1e-3
        kw["plants"] = [DcMotorPlant(K_A=g, delay=float(d)) for g, d in zip(gains, delays, strict=True)]
    if case == "stop":
        ref = simulate(tiled, thetas, s)
        kw["early_stop"] = EarlyStop((1.0, 0.0, 0.0, 0.0), np.quantile(ref.ise, 0.4) * np.ones(P))
    a = _arrays(simulate(tiled, thetas, s, full=case == "record", **kw))
    b = _arrays(simulate(plain, thetas, s, full=case == "record", **kw))
    assert a.keys() == b.keys()
    live = a["status"] == 0  # (a stopped lane's record after its stop depends on its block-mates)
    for name in a:
        x, y = a[name], b[name]
        if name == "sat_time":  # the saturation never clips
            assert not y.any()
        if case == "stop" and x.ndim == 2:  # (a record: candidates x samples)
            x, y = x[live], y[live]
        assert x.tobytes() == y.tobytes(), name
    if case == "stop":
        assert 0 < np.count_nonzero(a["status"] == -1) < P


@pytest.mark.parametrize("case", ["step", "events"])
def test_complex_modes_tiled_equal_the_plain_step(case: str) -> None:
    """A FOPID of derivative order mu in (1, 2): 1 + N_F s^-mu has a complex pair of roots (Dakua & Pati's
    second box, Table 9), the tile's complex modes; mixed with candidates of real modes only (their complex
    slot padded) in one block of 37 lanes (an edge tile), with a full record."""
    rng = np.random.default_rng(7)
    thetas = rng.uniform([0.0, 0.0, 0.0, 0.0, 1.05], [75.0, 75.0, 75.0, 2.0, 2.0], (37, 5))
    thetas[::3, 4] = rng.uniform(0.1, 0.9, thetas[::3].shape[0])  # real modes only
    tiled, plain = _loops("error", 0.01, fractional=True)
    poles = tiled.controller.population_modes(thetas).poles
    cplx = (np.abs(poles.imag) > 0).any(axis=1)
    assert 0 < np.count_nonzero(cplx) < len(thetas)  # both kinds in the block
    s = SimulationSettings(t_final=1.2, record_points=1200)
    kw: dict[str, object] = {}
    if case == "events":
        kw["excitation"] = Excitation(r=Signal.step(1.0, at=0.3), d_y=Signal.step(0.1, at=0.8))
    a = _arrays(simulate(tiled, thetas, s, full=True, **kw))
    b = _arrays(simulate(plain, thetas, s, full=True, **kw))
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


def test_a_fractional_dead_time_takes_the_plain_step_and_keeps_its_bits() -> None:
    """At a dead time between samples the kernel keeps the plain step; the two loops above still agree."""
    rng = np.random.default_rng(5)
    thetas = rng.uniform([0.0, 0.0, 0.0], [75.0, 75.0, 75.0], (20, 3))
    tiled, plain = _loops("error", 0.0137)
    s = SimulationSettings(t_final=1.0)
    a, b = _arrays(simulate(tiled, thetas, s)), _arrays(simulate(plain, thetas, s))
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name


@pytest.mark.parametrize("jump", [False, True])
def test_the_fractional_read_is_one_written_fma_on_every_lane(jump: bool) -> None:
    """w0 = fma(1 - f, a0, f b) exactly, on the vectorized lanes and the scalar remainder alike (37 lanes):
    left to LLVM's contraction, a process that compiled the kernel and one that loaded numba's cache rounded
    it differently. The exact reference: the same sum in rationals, rounded once (Fraction -> float)."""
    from fractions import Fraction

    from fopidlab.sim.kernel_ring import _read_delayed

    rng = np.random.default_rng(3)
    nb, f = 37, 0.7000000000000011  # (a dead time of 13.7 steps: its fraction as the kernel computes it)
    ring, jring = rng.normal(size=(4, nb)), rng.normal(size=(4, nb))
    w0, w1 = np.empty(nb), np.empty(nb)
    _read_delayed(ring, jring, 1, 0, 2, jump, jump, f, w0, w1, nb)
    g = 1.0 - f
    for j in range(nb):
        a0 = ring[1, j] - jring[1, j] if jump else ring[1, j]
        a1 = ring[2, j] - jring[2, j] if jump else ring[2, j]
        assert w0[j] == float(Fraction(g) * Fraction(a0) + Fraction(f * ring[0, j])), j
        assert w1[j] == float(Fraction(g) * Fraction(a1) + Fraction(f * ring[1, j])), j


@pytest.mark.parametrize("jump", [False, True])
def test_a_whole_step_dead_time_reads_the_samples_themselves(jump: bool) -> None:
    """f = 0 (a dead time of whole steps, docs/performance.md round 14): w0 and w1 are the history's samples
    (w1 less its jump), bit for bit, on the vectorized lanes and the remainder, also where the former
    fma(1, a, 0 b) was not a: a = -0 beside b >= 0 (it gave +0) and a beside a non-finite b (it gave NaN)."""
    from fopidlab.sim.kernel_ring import _read_delayed, _read_delayed_hold

    rng = np.random.default_rng(4)
    nb = 37
    ring, jring = rng.normal(size=(4, nb)), rng.normal(size=(4, nb))
    ring[1, :5], ring[0, :5] = -0.0, 1.0  # a = -0 at s0 = 1, its neighbour s0m = 0 positive
    ring[0, 5:9], ring[0, 9:12] = np.inf, np.nan
    ring[2, 12:15], ring[1, 12:15] = -0.0, 2.0  # (w1's a = -0 at s1 = 2, its neighbour s0)
    w0, w1 = np.empty(nb), np.empty(nb)
    _read_delayed(ring, jring, 1, 0, 2, False, jump, 0.0, w0, w1, nb)
    assert w0.tobytes() == ring[1].tobytes()
    assert w1.tobytes() == (ring[2] - jring[2] if jump else ring[2]).tobytes()
    _read_delayed_hold(ring, jring, 1, 0, 3, False, 0.0, w0, w1, nb)
    assert w0.tobytes() == ring[1].tobytes() and w1.tobytes() == ring[3].tobytes()


def test_the_module_is_what_its_generator_writes() -> None:
    gen = REPO / "tools" / "gen_kernel_tile.py"
    res = subprocess.run([sys.executable, str(gen), "--check"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
