"""The feedback path open (:func:`simulate_open_loop`): a measured plant input through each loop's
nonlinearity chain, dead time and plant, in the one kernel with no controller (the diagnosis' record
simulations).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.discretization import (
    delayed_input_weights,
    foh_modal,
    split_delay,
)
from fopidlab.models.nonlinearities import (
    N_PARAMS,
)
from fopidlab.sim.kernel import kernel_for_codes
from fopidlab.sim.loop import _NO_INPUT, _NO_SAMPLER, N_ACC, OpenLoopOutcome
from fopidlab.sim.packing import _contig, plant_state_space

if TYPE_CHECKING:
    from fopidlab.sim.loop import Loop


def simulate_open_loop(
    loops: Sequence[Loop],
    u: np.ndarray,
    dt: float,
    hold: str = "foh",
    *,
    nl_params: np.ndarray | None = None,
    block: int = 64,
) -> OpenLoopOutcome:
    """The feedback path open: the sampled input ``u`` (N samples, step ``dt``) through each loop's
    nonlinearity chain, dead time and plant (its controller is ignored), every loop in one engine call
    (:func:`_kernel` with the measured input in the controller's place) per chain of operators. ``hold``:
    "foh" (input linear between samples) or "zoh" (input held: every sample is a jump of the plant-input
    history, read with its left and right limits). ``nl_params`` (n_nonlinearities x P x N_PARAMS) overrides
    the chains' parameters. Exact for the hold at the record step, so no sub-steps (nothing reacts to a
    jump): one level, M = 1. The plant is at rest at t = 0, the input zero before the record; the record
    holds the right limits (a biproper plant's output at a held input's switch). A candidate whose output
    turns non-finite predicts NaN."""
    if hold not in ("foh", "zoh"):
        raise ConfigError(f"hold must be 'foh' or 'zoh', got {hold!r}")
    u = _contig(u).ravel()
    if not u.flags.writeable:  # a read-only input is another kernel signature: a second ~30 s numba compile
        u = u.copy()
    P, N = len(loops), u.size
    y = np.zeros((P, N))
    v = np.zeros((P, N))
    if not (P and N):
        return OpenLoopOutcome(t=np.arange(N) * dt, y=y, v=v)
    chain_keys = [tuple(nl.code for nl in lp.nonlinearities) for lp in loops]
    cache: dict[tuple, tuple] = {}
    for key in dict.fromkeys(chain_keys):
        rows = np.array([i for i, k in enumerate(chain_keys) if k == key])
        Pg = rows.size
        n_blocks = -(-Pg // max(1, int(block)))
        nb = -(-Pg // n_blocks)
        P_pad = n_blocks * nb
        keys = []
        for i in rows:
            plant = loops[i].plant
            A, B, C, D = plant_state_space(plant)  # memoized (read-only): a fit repeats its plants
            ck = (A.tobytes(), B.tobytes(), C.tobytes(), D.tobytes(), A.shape, float(plant.delay))
            if ck not in cache:
                Dv = float(D.ravel()[0]) if D.size else 0.0
                if not A.size:
                    Ph, g0, g1 = np.zeros((0, 0)), np.zeros(0), np.zeros(0)
                elif hold == "foh":
                    Ph, g0, g1 = foh_modal(A, B, dt)
                else:  # the held input switches f dt into the step: the split ZOH pair
                    Ph, G, _, _ = delayed_input_weights(A, B, Dv, float(plant.delay), dt, "zoh")
                    g0, g1 = G[0], G[1]
                cache[ck] = (Ph, g0, g1, C.ravel(), Dv, float(plant.delay))
            keys.append(ck)
        shared = len(set(keys)) == 1  # one plant (and dead time): the engine's shared plant step
        mats = [cache[keys[0]]] if shared else [cache[k] for k in keys]
        K = 1 if shared else P_pad
        n = max(1, max(m[0].shape[0] for m in mats))
        Phi, G0, G1 = np.zeros((1, n, n, K)), np.zeros((1, n, K)), np.zeros((1, n, K))
        Cp, Dp, Lp = np.zeros((n, K)), np.zeros(K), np.zeros(K)
        for j, (Ph, g0, g1, Cv, Dv, L) in enumerate(mats):
            m = Ph.shape[0]
            Phi[0, :m, :m, j], G0[0, :m, j], G1[0, :m, j], Cp[:m, j] = Ph, g0, g1, Cv
            Dp[j], Lp[j] = Dv, L
        chain = loops[rows[0]].nonlinearities
        S = len(chain)
        prm = np.zeros((S, N_PARAMS, P_pad))
        nls0 = np.zeros((S, P_pad))
        for j, i in enumerate(rows):
            for s_, nl in enumerate(loops[i].nonlinearities):
                prm[s_, :, j] = nl.params()
                nls0[s_, j] = nl.initial_state()
        if nl_params is not None:
            prm[:, :, :Pg] = (
                np.asarray(nl_params, dtype=float)[:, rows].reshape(S, Pg, N_PARAMS).transpose(0, 2, 1)
            )
        prm[:, :, Pg:] = prm[:, :, :1]  # padded lanes run the first set: a zero quantizer step would divide
        codes = np.array([nl.code for nl in chain], dtype=np.int64)
        one = np.ones(1, dtype=np.int64)
        zero = np.zeros(1)
        rec_y = np.zeros((N, P_pad))
        rec_u = np.zeros((N, P_pad))
        rec_v = np.zeros((N, P_pad))
        status = np.zeros(P_pad, dtype=np.int8)
        kernel_for_codes(codes)(
            nb, float(dt), np.zeros(1, dtype=np.int64), np.array([N - 1], dtype=np.int64), zero, zero, zero,
            one, Phi, G0, G1, Cp, Dp, np.zeros((n, K)), Lp,
            np.zeros((1, 6, n_blocks, 0, nb)), np.zeros((1, 6, n_blocks, 2, 0, nb)),
            np.zeros(P_pad), np.zeros(P_pad), codes, prm, nls0, 1, np.inf,
            np.zeros(4), np.full(P_pad, np.inf), np.zeros((N_ACC, P_pad)), np.zeros(P_pad), status,
            rec_y, rec_u, rec_v, True,
            zero, zero, _NO_INPUT, 0.0, 0, u, hold == "zoh", np.zeros(P_pad), *_NO_SAMPLER, False,
        )  # fmt: skip
        yg, vg = rec_y[:, :Pg].T, rec_v[:, :Pg].T
        for j in range(Pg):
            Dv, L = mats[0 if shared else j][4:]
            if Dv != 0.0:
                _feed_through_right_limits(yg[j], vg[j], Dv, L, dt, hold)
        yg[status[:Pg] != 0] = np.nan
        y[rows] = yg
        v[rows] = vg
    return OpenLoopOutcome(t=np.arange(N) * dt, y=y, v=v)


def _feed_through_right_limits(
    y: np.ndarray, v: np.ndarray, D: float, L: float, dt: float, hold: str
) -> None:
    """A biproper plant's open-loop record at the right limits, in place: the engine's output at a sample is
    C x + D w(t_k - L) with w's left limit at a jump (and the plant at rest, w = 0, at t = 0); the record
    holds what follows the jump. ZOH with a dead time of whole samples: every sample is one, of
    v[k - Di] - v[k - Di - 1]; the FOH input is continuous but at t = 0 (w jumps to (1 - f) v[0] when
    L < dt)."""
    Di, f = split_delay(L, dt)
    if hold == "foh":
        if Di == 0:
            y[0] += D * (1.0 - f) * v[0]
    elif f == 0.0 and Di < y.size:
        jump = np.diff(v, prepend=0.0)
        y[Di:] += D * jump[: y.size - Di]
