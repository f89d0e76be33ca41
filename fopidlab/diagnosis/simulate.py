"""Simulating the nominal and the extended models on a record (the choices made there, in one place).

* **Open loop**: the plant is discretized *exactly* at the data's sample time ``dt`` for a **zero-order-hold**
  input (``hold: zoh``, the default: a digital actuator holds each command for one sample); a dead time
  ``L = (D + f) dt`` with fractional part ``f`` is exact as well (the held input switches inside the sample,
  the modified z-transform: two input matrices, :func:`discretize`). ``hold: foh`` treats the input as
  piecewise linear between samples instead (a smooth analogue input), with the delayed input interpolated
  linearly. The input nonlinearity chain acts on the held samples (exact for a held input), through the
  library's single operator definition :func:`fopidlab.models.nonlinearities.nl_step_scalar`. Every candidate
  model has its own discretized matrices, so a whole parameter grid is one compiled call
  (:func:`_open_loop_kernel`). The record starts at rest: zero state, zero input before the first sample.
* **Closed loop**, continuous controller: :func:`simulate_closed_loop`, a batched kernel (every candidate its
  own plant, dead time and nonlinearity chain; one controller) with the discretization of
  :func:`fopidlab.sim.engine.simulate` -- exact FOH modes, the reference through the ZOH gain, the dead time
  as an interpolated input history, the same start-transient sub-stepping -- at ``dt / substeps``; for a
  single reference step it equals ``simulate`` to round-off (tested), so the extended model runs here as
  ``fopidlab simulate`` runs it. The reference may change several times (a later step's derivative kick is
  then resolved at the base step only). A *sampled* controller (``discrete_fopid``) goes through
  :func:`fopidlab.sim.engine.simulate` (its sampled kernel), one call per plant variant, and needs a single
  reference step. The simulation starts at the first reference change, at rest at the output offset.

Both kernels live here together so that they can be replaced by the core engine in one place.
:class:`ModelSimulator` is what the fitting sees: a batch of effect sets in, simulated outputs out.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import numba
import numpy as np
import scipy.linalg

from fopidlab.diagnosis.data import Data, reference_step
from fopidlab.diagnosis.extensions import Context, apply_output_effects, extended_loop
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.errors import ConfigError
from fopidlab.models.nonlinearities import N_PARAMS, kernel_for, nl_step_scalar
from fopidlab.models.plants import ArxPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import (
    Loop,
    Outcome,
    SimulationSettings,
    foh_matrices,
    mode_coefficients,
    phi12,
    simulate,
    stage_schedule,
    start_level,
)


def _gamma(A: np.ndarray, B: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{A tau}, int_0^tau e^{A s} ds B) by one matrix exponential of the augmented matrix."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * tau
    M[:n, n] = B[:, 0] * tau
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n]


def discretize(plant: Plant, h: float, hold: str = "zoh") -> tuple[np.ndarray, ...]:
    """Exact discretization at step ``h`` including the plant's dead time.

    Returns ``Phi (n, n), G (3, n), C (n,), H (3,), D`` with ``x[k+1] = Phi x[k] + sum_j G[j] v[k-D-1+j]`` and
    ``y[k] = C x[k] + sum_j H[j] v[k-D-1+j]``, where ``L = (D + f) h``. ZOH: the delayed held input switches
    from ``v[k-D-1]`` to ``v[k-D]`` at ``f h`` into the sample (``G[0] = e^{A(1-f)h} Gamma(f h)``,
    ``G[1] = Gamma((1-f) h)``). FOH: the delayed input is the linear interpolation of the samples, and the
    ramp-invariant pair (G0, G1) of :func:`fopidlab.sim.engine.foh_matrices` is spread over three samples.
    """
    return _discretize(*_ss_phi(plant, h), float(plant.delay), h, hold)


_SS_CACHE: dict[tuple[str, float], tuple[np.ndarray, ...]] = {}


def _ss_phi(plant: Plant, h: float) -> tuple[Any, ...]:
    """(A, B, C, D, Phi, Gamma(h), modal) of the delay-free plant, cached: a dead-time grid reuses one
    realization. ``modal`` = (eigenvalues, V, V^-1 B) when A is diagonalizable with a well-conditioned
    eigenbasis (then Gamma(tau) for any tau costs a few flops instead of a matrix exponential), else None."""
    key = (plant_key(plant, with_delay=False), h)
    hit = _SS_CACHE.get(key)
    if hit is None:
        A, B, C, Dm = plant.state_space()
        modal = None
        if A.size:
            Phi, Gh = _gamma(A, B, h)
            lam, V = np.linalg.eig(A)
            if np.linalg.cond(V) < 1e6:
                modal = (lam, V, np.linalg.solve(V, B[:, 0].astype(complex)))
        else:
            Phi, Gh = np.zeros((0, 0)), np.zeros(0)
        if len(_SS_CACHE) > 256:
            _SS_CACHE.clear()
        hit = _SS_CACHE[key] = (A, B, C, Dm, Phi, Gh, modal)
    return hit


def _gamma_tau(A: np.ndarray, B: np.ndarray, modal: Any, tau: float) -> np.ndarray:
    """Gamma(tau) = int_0^tau e^{A s} ds B, modally when possible: V diag(tau phi1(lambda tau)) V^-1 B with
    phi1(z) = (e^z - 1)/z (its series near 0, so an integrator's lambda = 0 is exact)."""
    if modal is None:
        return _gamma(A, B, tau)[1]
    lam, V, W = modal
    z = lam * tau
    small = np.abs(z) < 1e-3
    zs = np.where(small, 1.0, z)
    phi1 = np.where(small, 1.0 + z / 2.0 + z * z / 6.0 + z**3 / 24.0, np.expm1(zs) / zs)
    return np.real(V @ (tau * phi1 * W))


def _discretize(A, B, C, Dm, Phi, Gh, modal, L: float, h: float, hold: str) -> tuple[np.ndarray, ...]:
    n = A.shape[0]
    Dd = float(Dm.ravel()[0]) if Dm.size else 0.0
    Dint = int(math.floor(L / h + 1e-9))
    f = L / h - Dint
    if f < 1e-9:
        f = 0.0
    G = np.zeros((3, n))
    H = np.zeros(3)
    if n == 0:
        pass
    elif hold == "zoh":
        # Gamma(h) = Gamma((1-f) h) + e^{A(1-f)h} Gamma(f h): the first-part matrix is the difference
        G[1] = _gamma_tau(A, B, modal, (1.0 - f) * h) if f > 0 else Gh
        G[0] = Gh - G[1]
    else:
        _, G0, G1 = foh_matrices(A, B, h)
        G0, G1 = G0[:, 0], G1[:, 0]
        G[0] = f * G0
        G[1] = (1.0 - f) * G0 + f * G1
        G[2] = (1.0 - f) * G1
    if hold == "zoh":
        H[0 if f > 0 else 1] = Dd
    else:
        H[0], H[1] = f * Dd, (1.0 - f) * Dd
    return Phi, G, C.ravel().copy(), H, Dint


@numba.njit(cache=True)
def _open_loop_kernel(u, codes, prm, Phi, G, C, H, Dint, y_out, v_out):  # pragma: no cover - compiled
    """Every candidate p: input chain (codes[p], prm[p]) on the samples of u, then the exact recursion."""
    P, N = y_out.shape
    S = codes.shape[1]
    n = Phi.shape[1]
    st = np.zeros(S)
    x = np.zeros(n)
    xn = np.zeros(n)
    for p in range(P):
        for s in range(S):
            st[s] = 0.0
        for k in range(N):
            val = u[k]
            for s in range(S):
                val, st[s] = nl_step_scalar(
                    codes[p, s], prm[p, s, 0], prm[p, s, 1], prm[p, s, 2], prm[p, s, 3], val, st[s]
                )
            v_out[p, k] = val
        for i in range(n):
            x[i] = 0.0
        D = Dint[p]
        for k in range(N):
            w0 = 0.0
            w1 = 0.0
            w2 = 0.0
            j = k - D - 1
            if j >= 0:
                w0 = v_out[p, min(j, N - 1)]
            if j + 1 >= 0:
                w1 = v_out[p, min(j + 1, N - 1)]
            if j + 2 >= 0:
                w2 = v_out[p, min(j + 2, N - 1)]
            yy = H[p, 0] * w0 + H[p, 1] * w1 + H[p, 2] * w2
            for i in range(n):
                yy += C[p, i] * x[i]
            y_out[p, k] = yy
            for i in range(n):
                acc = G[p, 0, i] * w0 + G[p, 1, i] * w1 + G[p, 2, i] * w2
                for l in range(n):
                    acc += Phi[p, i, l] * x[l]
                xn[i] = acc
            for i in range(n):
                x[i] = xn[i]


def simulate_open_loop(loops: Sequence[Loop], u: np.ndarray, dt: float, hold: str = "zoh") -> np.ndarray:
    """Outputs (P, N) of each loop's plant + nonlinearity chain driven by the sampled input ``u`` (no
    controller), all candidates in one compiled call."""
    u = np.ascontiguousarray(u, dtype=float)
    P, N = len(loops), u.size
    cache: dict[str, tuple[np.ndarray, ...]] = {}
    mats = []
    for lp in loops:
        key = plant_key(lp.plant)
        if key not in cache:
            cache[key] = discretize(lp.plant, dt, hold)
        mats.append(cache[key])
    n = max(1, max(m[0].shape[0] for m in mats))
    S = max(1, max(len(lp.nonlinearities) for lp in loops))
    Phi = np.zeros((P, n, n))
    G = np.zeros((P, 3, n))
    C = np.zeros((P, n))
    H = np.zeros((P, 3))
    Dint = np.zeros(P, dtype=np.int64)
    codes = np.zeros((P, S), dtype=np.int64)
    prm = np.zeros((P, S, N_PARAMS))
    for p, (lp, (Ph, Gp, Cp, Hp, Dp)) in enumerate(zip(loops, mats, strict=True)):
        m = Ph.shape[0]
        Phi[p, :m, :m] = Ph
        G[p, :, :m] = Gp
        C[p, :m] = Cp
        H[p] = Hp
        Dint[p] = Dp
        for s, nl in enumerate(lp.nonlinearities):
            codes[p, s] = nl.code
            prm[p, s] = nl.params()
    y = np.zeros((P, N))
    v = np.zeros((P, N))
    kernel_for(_open_loop_kernel, codes)(u, codes, prm, Phi, G, C, H, Dint, y, v)
    return y


def plant_key(plant: Plant, with_delay: bool = True) -> str:
    num, den = plant.transfer_function()
    key = f"{type(plant).__name__}|{np.asarray(num).tobytes().hex()}|{np.asarray(den).tobytes().hex()}"
    return f"{key}|{plant.delay!r}" if with_delay else key


@numba.njit(cache=True)
def _closed_loop_kernel(
    r,
    rec_every,
    stage_M,
    stage_n,
    h_s,
    Phi_s,
    G0_s,
    G1_s,
    C,
    Dp,
    L,
    ma_s,
    mbr_s,
    mby0_s,
    mby1_s,
    d_e,
    d_y,
    codes,
    prm,
    y_out,
    u_out,
    v_hist,
    t_hist,
):  # pragma: no cover - compiled
    """Every candidate p (own plant matrices per stage, own dead time, own nonlinearity chain) in the loop
    with one controller (modes ``m*_s``, direct terms ``d_e``, ``d_y``), driven by the piecewise-constant
    reference ``r`` (one value per record sample). Same discretization as :mod:`fopidlab.sim.engine`: FOH
    for plant and controller modes, the reference through the exact ZOH gain, the dead time as a history of
    the plant input read with linear interpolation (zero before t = 0; at the jump at t = 0 a step ending
    there uses the left limit, a step starting there the right one; a dead time shorter than the step holds
    the latest sample)."""
    P, N = y_out.shape
    n = Phi_s.shape[2]
    Mm = ma_s.shape[1]
    S = codes.shape[1]
    nst = stage_M.shape[0]
    st = np.zeros(S)
    x = np.zeros(n)
    xn = np.zeros(n)
    xm = np.zeros(Mm, dtype=np.complex128)
    dyt = d_e + d_y
    for p in range(P):
        for i in range(n):
            x[i] = 0.0
        for m in range(Mm):
            xm[m] = 0.0
        for s in range(S):
            st[s] = 0.0
        Lp = L[p]
        y = 0.0
        uu = d_e * r[0]
        val = uu
        for s in range(S):
            val, st[s] = nl_step_scalar(
                codes[p, s], prm[p, s, 0], prm[p, s, 1], prm[p, s, 2], prm[p, s, 3], val, st[s]
            )
        v_hist[0] = val
        t_hist[0] = 0.0
        nh = 1
        ptr = 0
        y_out[p, 0] = 0.0
        u_out[p, 0] = uu
        coarse = 0
        t = 0.0
        alive = True
        for q in range(nst):
            h = h_s[q]
            Mq = stage_M[q]
            for _kc in range(stage_n[q]):
                k_rec = coarse // rec_every  # record sample whose interval we are in
                rk = r[min(k_rec, N - 1)]
                for sub in range(Mq):
                    t_new = t + h
                    # delayed plant inputs at t - L and t_new - L
                    ta = t - Lp
                    tb = t_new - Lp
                    if ta < -1e-9 * h:
                        w0 = 0.0
                    else:
                        while ptr + 1 < nh and t_hist[ptr + 1] <= ta:
                            ptr += 1
                        if ptr + 1 < nh:
                            fr = (ta - t_hist[ptr]) / (t_hist[ptr + 1] - t_hist[ptr])
                            w0 = (1.0 - fr) * v_hist[ptr] + fr * v_hist[ptr + 1]
                        else:
                            w0 = v_hist[nh - 1]
                    if tb <= 1e-9 * h:
                        w1 = 0.0
                    elif tb >= t_hist[nh - 1]:
                        w1 = v_hist[nh - 1]
                    else:
                        j = ptr
                        while j + 1 < nh and t_hist[j + 1] <= tb:
                            j += 1
                        fr = (tb - t_hist[j]) / (t_hist[j + 1] - t_hist[j])
                        w1 = (1.0 - fr) * v_hist[j] + fr * v_hist[j + 1]
                    ynew = Dp[p] * w1
                    for i in range(n):
                        acc = G0_s[q, p, i] * w0 + G1_s[q, p, i] * w1
                        for l in range(n):
                            acc += Phi_s[q, p, i, l] * x[l]
                        xn[i] = acc
                    for i in range(n):
                        x[i] = xn[i]
                        ynew += C[p, i] * xn[i]
                    # reference value at t_new (right-continuous): the next record interval if we reach it
                    k_next = (coarse + (1 if sub == Mq - 1 else 0)) // rec_every
                    r_new = r[min(k_next, N - 1)]
                    uu = d_e * r_new - dyt * ynew
                    for m in range(Mm):
                        xm[m] = ma_s[q, m] * xm[m] + mbr_s[q, m] * rk + mby0_s[q, m] * y + mby1_s[q, m] * ynew
                        uu += xm[m].real
                    val = uu
                    for s in range(S):
                        val, st[s] = nl_step_scalar(
                            codes[p, s], prm[p, s, 0], prm[p, s, 1], prm[p, s, 2], prm[p, s, 3], val, st[s]
                        )
                    v_hist[nh] = val
                    t_hist[nh] = t_new
                    nh += 1
                    t = t_new
                    y = ynew
                coarse += 1
                if coarse % rec_every == 0:
                    kk = coarse // rec_every
                    if kk < N:
                        y_out[p, kk] = y
                        u_out[p, kk] = uu
                if not (abs(y) < 1e8):
                    alive = False
                    break
            if not alive:
                break
        if not alive:
            for kk in range(N):
                y_out[p, kk] = np.nan


_FOH_CACHE: dict[tuple[str, float], tuple[np.ndarray, ...]] = {}


def _mode_coefficients(modes: Any, h: float) -> tuple[np.ndarray, ...]:
    """Per controller mode (a, b_r, b_y0, b_y1) with x[k+1] = a x[k] + b_r r + b_y0 y[k] + b_y1 y[k+1]: the
    exact step for a piecewise-linear y (FOH) and a piecewise-constant r (ZOH) of
    :func:`fopidlab.sim.engine.mode_coefficients`, which gives it in the shifted form g = a b1 + b0."""
    a, g, b_r, b1 = mode_coefficients(modes, h)
    return a, b_r, g - a * b1, b1


def _foh(A: np.ndarray, B: np.ndarray, modal: Any, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact FOH (ramp-invariant) matrices Phi, G0, G1 at step h, as :func:`fopidlab.sim.engine.foh_matrices`,
    modally when the eigenbasis is well conditioned: G1 = V diag(h phi2(lambda h)) V^-1 B and
    G0 = V diag(h phi1(lambda h)) V^-1 B - G1 (phi1, phi2 of fopidlab.sim.engine)."""
    if modal is None:
        Phi, G0, G1 = foh_matrices(A, B, h)
        return Phi, G0[:, 0], G1[:, 0]
    lam, V, W = modal
    phi1, phi2 = phi12(lam * h)
    Vinv = np.linalg.inv(V)
    Phi = np.real((V * np.exp(lam * h)[None, :]) @ Vinv)
    g1 = np.real(V @ (h * phi2 * W))
    g0 = np.real(V @ (h * phi1 * W)) - g1
    return Phi, g0, g1


def simulate_closed_loop(
    loops: Sequence[Loop], r: np.ndarray, dt: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """(y, u), each (P, N): every loop (one shared controller, own plant and nonlinearities) on the record's
    reference ``r`` (piecewise constant, one value per sample of step ``dt``), simulated at ``dt / substeps``
    with the start-transient sub-stepping schedule of :func:`fopidlab.sim.engine.stage_schedule`. For a
    single reference step this is the computation :func:`fopidlab.sim.engine.simulate` does (tests check the
    agreement); a later reference step is resolved at the base step only (its derivative kick is spread over
    one step of ``dt / substeps``)."""

    r = np.ascontiguousarray(r, dtype=float)
    P, N = len(loops), r.size
    ctrl = loops[0].controller
    modes = ctrl.population_modes(ctrl.theta()[None, :])
    keep = modes.c[0] != 0
    h0 = dt / substeps
    L = np.array([float(lp.plant.delay) for lp in loops])
    st0 = SimulationSettings(t_final=(N - 1) * dt, dt=h0)
    sched = stage_schedule(int(start_level(modes, st0)[0]), float(L.max()), st0)
    stage_M = np.array([m for m, _ in sched], dtype=np.int64)
    stage_n = np.array([k for _, k in sched], dtype=np.int64)
    h_s = h0 / stage_M
    nst = len(sched)
    ss = [_ss_phi(lp.plant, h0) for lp in loops]
    n = max(1, max(m[0].shape[0] for m in ss))
    Phi_s = np.zeros((nst, P, n, n))
    G0_s = np.zeros((nst, P, n))
    G1_s = np.zeros((nst, P, n))
    C = np.zeros((P, n))
    Dp = np.zeros(P)
    for p, (lp, (A, B, Cc, Dm, _, _, modal)) in enumerate(zip(loops, ss, strict=True)):
        m = A.shape[0]
        C[p, :m] = Cc.ravel()
        Dp[p] = float(Dm.ravel()[0]) if Dm.size else 0.0
        key0 = plant_key(lp.plant, with_delay=False)
        for q in range(nst):
            if m == 0:
                continue
            hq = float(h_s[q])
            hit = _FOH_CACHE.get((key0, hq))
            if hit is None:
                if len(_FOH_CACHE) > 4096:
                    _FOH_CACHE.clear()
                hit = _FOH_CACHE[(key0, hq)] = _foh(A, B, modal, hq)
            Phi_s[q, p, :m, :m] = hit[0]
            G0_s[q, p, :m] = hit[1]
            G1_s[q, p, :m] = hit[2]
    ma, mbr, mby0, mby1 = [], [], [], []
    for q in range(nst):
        a, b_r, b_y0, b_y1 = _mode_coefficients(modes, float(h_s[q]))
        (
            ma.append(a[0, keep]),
            mbr.append(b_r[0, keep]),
            mby0.append(b_y0[0, keep]),
            mby1.append(b_y1[0, keep]),
        )
    S = max(1, max(len(lp.nonlinearities) for lp in loops))
    codes = np.zeros((P, S), dtype=np.int64)
    prm = np.zeros((P, S, N_PARAMS))
    for p, lp in enumerate(loops):
        for s_, nl in enumerate(lp.nonlinearities):
            codes[p, s_] = nl.code
            prm[p, s_] = nl.params()
    total = int(np.sum(stage_M * stage_n)) + 2
    y = np.zeros((P, N))
    u = np.zeros((P, N))
    cplx = np.complex128
    kernel_for(_closed_loop_kernel, codes)(
        r,
        int(substeps),
        stage_M,
        stage_n,
        h_s,
        Phi_s,
        G0_s,
        G1_s,
        C,
        Dp,
        L,
        np.array(ma, dtype=cplx).reshape(nst, -1),
        np.array(mbr, dtype=cplx).reshape(nst, -1),
        np.array(mby0, dtype=cplx).reshape(nst, -1),
        np.array(mby1, dtype=cplx).reshape(nst, -1),
        float(modes.d_e[0]),
        float(modes.d_y[0]),
        codes,
        prm,
        y,
        u,
        np.zeros(total),
        np.zeros(total),
    )
    return y, u


def simulate_variants(
    loops: Sequence[Loop], settings: SimulationSettings, *, full: bool = False
) -> Iterator[tuple[list[int], Outcome]]:
    """Run ``loops`` through :func:`fopidlab.sim.engine.simulate`, one batched call per plant variant and
    chain of operator kinds (the operators' parameters and the controller batched): yields (the indices into
    ``loops`` of a group, its outcome). Why: the engine batches parameter sets of one loop, and a grid of
    nonlinearity sizes is one loop with many parameter sets."""
    groups: dict[tuple, list[int]] = {}
    for i, lp in enumerate(loops):
        groups.setdefault((plant_key(lp.plant), tuple(nl.code for nl in lp.nonlinearities)), []).append(i)
    for idx in groups.values():
        lp = loops[idx[0]]
        S = len(lp.nonlinearities)
        nl_params = None
        if S:
            nl_params = np.zeros((S, len(idx), N_PARAMS))
            for j, i in enumerate(idx):
                for s_, nl in enumerate(loops[i].nonlinearities):
                    nl_params[s_, j] = nl.params()
        thetas = np.repeat(lp.controller.theta()[None, :], len(idx), axis=0)
        yield idx, simulate(lp, thetas, settings, full=full, nl_params=nl_params)


class ModelSimulator:
    """Simulates candidate models (effect sets) on one record: predictions of y (and u) at its samples."""

    def __init__(self, nominal: Loop, data: Data, settings: DiagnosisSettings) -> None:
        if isinstance(nominal.plant, ArxPlant):  # its continuous equivalent once (a matrix logarithm)
            num, den = nominal.plant.transfer_function()
            plant = TransferFunctionPlant(
                num=[float(c) for c in num], den=[float(c) for c in den], delay=nominal.plant.delay
            )
            nominal = Loop(plant, nominal.controller, list(nominal.nonlinearities))
        self.nominal = nominal
        self.data = data
        self.settings = settings
        self.closed = data.kind == "closed"
        self.n_calls = 0
        if self.closed:
            self.step = reference_step(data)
        u_nom = self._u_nominal()
        mag = np.abs(u_nom[np.isfinite(u_nom)])
        u_scale = float(np.percentile(mag, 99.5)) if mag.size else 1.0
        u_typ = float(np.median(mag)) if mag.size else 1.0
        self.ctx = Context(
            dt=data.dt,
            T=float(data.t[-1]),
            u_scale=u_scale if u_scale > 0 else 1.0,
            y_scale=float(np.std(data.y)) or 1.0,
            u_typical=u_typ if u_typ > 0 else u_scale or 1.0,
            y_max=float(np.max(data.y)),
        )

    def _u_nominal(self) -> np.ndarray:
        if not self.closed:
            assert self.data.u is not None
            return self.data.u
        _, u = self.run([{}], want_u=True)
        return u[0]

    def run(self, effect_sets: Sequence[dict[str, float]], want_u: bool = False) -> tuple[np.ndarray, Any]:
        """(y (P, N), u (P, N) or None) for each effect set (a dict extension -> parameter)."""
        self.n_calls += 1
        loops = [extended_loop(self.nominal, eff, gain_in_plant=False)[0] for eff in effect_sets]
        off = np.asarray([float(e.get("offset", 0.0)) for e in effect_sets])[:, None]
        d = self.data
        if not self.closed:
            assert d.u is not None
            y_open = simulate_open_loop(loops, d.u, d.dt, self.settings.hold)
            return apply_output_effects(list(effect_sets), y_open), None
        assert d.r is not None
        i0 = self.step.index
        y = np.zeros((len(loops), d.n))
        u = np.zeros((len(loops), d.n))
        if self.nominal.controller.sampled:
            yy, uu = self._sampled(loops)
        else:
            yy, uu = simulate_closed_loop(loops, d.r[i0:], d.dt, self.settings.substeps)
        y[:, i0:] = yy
        u[:, i0:] = uu
        return y + off, (u if want_u else None)

    def _sampled(self, loops: list[Loop]) -> tuple[np.ndarray, np.ndarray]:
        """A sampled (discrete-time) controller: :func:`fopidlab.sim.engine.simulate` (its sampled kernel),
        one call per plant variant, the nonlinearity parameters batched. Its reference is one step."""
        d, st = self.data, self.step
        if st.n_changes > (0 if st.index == 0 else 1):
            raise ConfigError(
                f"{d.source}: the reference changes {st.n_changes} times; with a sampled controller the "
                "closed-loop diagnosis simulates a single reference step"
            )
        n_after = d.n - st.index
        h = d.dt / self.settings.substeps
        settings = SimulationSettings(
            t_final=(n_after - 1) * d.dt, dt=h, reference="step", amplitude=st.amplitude
        )
        P = len(loops)
        y = np.zeros((P, n_after))
        u = np.zeros((P, n_after))
        for idx, out in simulate_variants(loops, settings, full=True):
            tt = d.t[st.index :] - d.t[st.index]
            pos = np.searchsorted(out.t_rec, tt - 1e-6 * h)
            pos = np.clip(pos, 0, out.t_rec.size - 1)
            yy = out.y_rec[:, pos]
            yy = np.where((out.status != 0)[:, None], np.nan, yy)
            y[idx] = yy
            if out.u_rec is not None:
                u[idx] = out.u_rec[:, pos]
        return y, u
