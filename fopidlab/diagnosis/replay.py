"""Simulating the nominal and the extended models on a record (the choices made there, in one place).

Every simulation runs in the engine (:mod:`fopidlab.sim.engine`), one batched call for a whole set of
candidate models:

* **Open loop**: :func:`fopidlab.sim.engine.simulate_open_loop`, the record's input through each candidate's
  nonlinearity chain, dead time and plant, discretized *exactly* at the data's sample time ``dt`` for a
  **zero-order-hold** input (``hold: zoh``, the default: a digital actuator holds each command for one
  sample); a dead time ``L = (D + f) dt`` with fractional part ``f`` is exact as well (the held input switches
  inside the sample, :func:`fopidlab.models.discretization.delayed_input_weights`). ``hold: foh`` treats the
  input as piecewise linear between samples instead (a smooth analogue input), with the delayed input
  interpolated linearly. The record starts at rest: zero state, zero input before the first sample.
* **Closed loop**, continuous controller: :func:`simulate_closed_loop`, the engine with a plant and a
  nonlinearity chain per candidate (one controller) on the record's reference sequence, at ``dt / substeps``
  -- so the extended model runs here as ``fopidlab simulate`` runs it, and every reference change is resolved
  with the engine's sub-stepping. A *sampled* controller (``discrete_fopid``) goes through
  :func:`fopidlab.sim.engine.simulate` (its sampled-data variant), one call per plant variant
  (:func:`simulate_variants`), and needs a single reference step. The simulation starts at the first
  reference change, at rest at the output offset.

:class:`ModelSimulator` is what the fitting sees: a batch of effect sets in, simulated outputs out.
"""

from __future__ import annotations

import copy
import math
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from fopidlab.diagnosis import lockstep
from fopidlab.diagnosis.data import Data, StepInfo, reference_step, segment_steps
from fopidlab.diagnosis.extensions import Context, apply_input_effects, apply_output_effects, extended_loop
from fopidlab.diagnosis.friction import friction_call, friction_outputs, rows_per_call
from fopidlab.diagnosis.settings import DiagnosisSettings
from fopidlab.errors import ConfigError
from fopidlab.models.nonlinearities import N_PARAMS
from fopidlab.models.plants import ArxPlant, FractionalPlant, Plant, TransferFunctionPlant
from fopidlab.sim.engine import (
    Loop,
    Outcome,
    SimulationSettings,
    simulate,
    simulate_loops,
    simulate_open_loop,
)
from fopidlab.sim.excitation import Excitation, Signal

#: the friction loop's least number of sub-steps per sample (:attr:`ModelSimulator.friction_substeps`)
FRICTION_SUBSTEPS = 40
FRICTION_FINE_SAMPLES = 10_000


def plant_key(plant: Plant, with_delay: bool = True) -> str:
    """The plant's identity in the diagnosis' batches and memo: its type, its normalized transfer function's
    bits (a fractional plant: its terms) and, ``with_delay``, its dead time."""
    if isinstance(plant, FractionalPlant):  # its terms: expanding a realization's polynomials is slow
        key = f"{type(plant).__name__}|{plant.terms()}|{plant.approximation}"
    elif type(plant) is TransferFunctionPlant:
        key = _tf_key(plant)
    else:
        key = _coefficients_key(plant)
    return f"{key}|{plant.delay!r}" if with_delay else key


def _coefficients_key(plant: Plant) -> str:
    num, den = plant.transfer_function()
    return f"{type(plant).__name__}|{np.asarray(num).tobytes().hex()}|{np.asarray(den).tobytes().hex()}"


#: :func:`_coefficients_key` of transfer-function plants by their coefficient lists (a diagnosis asks ~10^4
#: times per case, for a few hundred distinct plants); cleared when full
_TF_KEYS: dict[tuple[tuple[float, ...], tuple[float, ...]], str] = {}
_TF_KEYS_SIZE = 4096


def _tf_key(plant: TransferFunctionPlant) -> str:
    """:func:`_coefficients_key`, memoized on the coefficients' values. Lists holding a zero are not
    memoized: 0.0 and -0.0 are equal keys with different bits (the key is the bits)."""
    values = (tuple(plant.num), tuple(plant.den))
    if 0.0 in values[0] or 0.0 in values[1]:
        return _coefficients_key(plant)
    key = _TF_KEYS.get(values)
    if key is None:
        if len(_TF_KEYS) >= _TF_KEYS_SIZE:
            _TF_KEYS.clear()
        key = _TF_KEYS[values] = _coefficients_key(plant)
    return key


def simulate_closed_loop(
    loops: Sequence[Loop], r: np.ndarray, dt: float, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """(y, u), each (P, N): every loop (one shared controller, own plant and nonlinearities) on the record's
    reference ``r`` (piecewise constant, one value per sample of step ``dt``), simulated by the engine
    (:func:`fopidlab.sim.engine.simulate_loops`) at ``dt / substeps``, recorded at the samples. Every
    reference change restarts the engine's sub-stepping, so a later step's derivative kick is resolved like
    the first one. A diverged candidate predicts NaN."""
    r = np.ascontiguousarray(r, dtype=float)
    N = r.size
    settings = SimulationSettings(t_final=(N - 1) * dt, dt=dt / substeps, record_dt=dt)
    exc = Excitation(r=Signal.from_samples(r, dt))
    out = simulate_loops(loops, settings, excitation=exc, full=True, costs=False)  # (the record only)
    y = np.where((out.status != 0)[:, None], np.nan, out.y_rec)
    assert out.u_rec is not None  # full=True records u
    return y, out.u_rec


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


def engine_plant(plant: Plant) -> Plant:
    """An ARX model as its continuous ZOH equivalent (one matrix logarithm, so the engine does not redo it
    for every candidate); any other plant as it is."""
    if not isinstance(plant, ArxPlant):
        return plant
    num, den = plant.transfer_function()
    return TransferFunctionPlant(num=[float(c) for c in num], den=[float(c) for c in den], delay=plant.delay)


class SimulationMemo:
    """The outputs of the engine calls already made on one record (:meth:`ModelSimulator.run`), least
    recently used dropped first once they hold more than :data:`MEMO_VALUES` numbers (~32 MB): a diagnosis
    of a 25,000-sample record makes ~1,000 calls."""

    def __init__(self) -> None:
        self._store: OrderedDict[tuple, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()
        self._size = 0

    def get(self, key: tuple) -> tuple[np.ndarray, np.ndarray | None] | None:
        hit = self._store.get(key)
        if hit is not None:
            self._store.move_to_end(key)
        return hit

    def put(self, key: tuple, value: tuple[np.ndarray, np.ndarray | None]) -> None:
        size = sum(a.size for a in value if a is not None)
        if size > MEMO_VALUES:
            return
        self._store[key] = value
        self._size += size
        while self._size > MEMO_VALUES:
            _, old = self._store.popitem(last=False)
            self._size -= sum(a.size for a in old if a is not None)


#: what :class:`SimulationMemo` keeps at most, in float64 values
MEMO_VALUES = 4_000_000


class ModelSimulator:
    """Simulates candidate models (effect sets) on one record: predictions of y (and u) at its samples."""

    def __init__(self, nominal: Loop, data: Data, settings: DiagnosisSettings) -> None:
        self.nominal = Loop(engine_plant(nominal.plant), nominal.controller, list(nominal.nonlinearities))
        self.data = data
        self.settings = settings
        self.closed = data.kind == "closed"
        self.n_calls = 0
        self.memo = SimulationMemo()
        self._nominal_plant_key: tuple[Plant, str] | None = None
        if self.closed:
            self.step = reference_step(data)
            self.seg_steps = segment_steps(data)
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
            y_peak=float(np.max(np.abs(data.y))) or 1.0,
            y_origin=float(data.y_offset),
            y_min=float(np.min(data.y)),
            # the record starts at rest at 0: a step from there is as large as the input's level
            u_span=float(np.ptp(np.concatenate([[0.0], u_nom[np.isfinite(u_nom)]]))) or 1.0,
        )

    def _u_nominal(self) -> np.ndarray:
        if not self.closed:
            assert self.data.u is not None
            return self.data.u
        _, u = self.run([{}], want_u=True)
        return u[0]

    def _nominal_key(self) -> str:
        """:func:`plant_key` of the nominal plant (once per simulator: :meth:`with_plant` makes a new one)."""
        if self._nominal_plant_key is None or self._nominal_plant_key[0] is not self.nominal.plant:
            self._nominal_plant_key = (self.nominal.plant, plant_key(self.nominal.plant))
        return self._nominal_plant_key[1]

    def with_plant(self, plant: Plant) -> ModelSimulator:
        """The same record and search ranges with another nominal plant (a re-fitted one): the ranges stay
        the original model's, so both fits search the same effect sizes."""
        other = copy.copy(self)
        other.nominal = Loop(engine_plant(plant), self.nominal.controller, list(self.nominal.nonlinearities))
        return other

    def run(
        self,
        effect_sets: Sequence[dict[str, float]],
        want_u: bool = False,
        plants: Sequence[Plant] | None = None,
    ) -> tuple[np.ndarray, Any]:
        """(y (P, N), u (P, N) or None) for each effect set (a dict extension -> parameter), each on the
        nominal plant or, given ``plants``, on its own (a re-fit's Jacobian: one batched call).

        Memoized per record (:attr:`memo`, shared with :meth:`with_plant`'s copies): a fit asks for the same
        batch again (a least-squares start scored after the fit, a re-fitted plant scored with its effects,
        the nominal model for every comparison), about one call in ten. The key is the whole batch -- each
        row's plant and effects, in order -- so a hit returns what the same engine call returned (a row's
        arithmetic may depend on its batch: a shared plant takes the engine's shared-plant path)."""
        self.n_calls += 1
        if plants is None:
            pk = [self._nominal_key()] * len(effect_sets)
        else:
            pk = [plant_key(engine_plant(p)) for p in plants]
        key = tuple(
            (pk[i], tuple((k, float(v).hex()) for k, v in eff.items())) for i, eff in enumerate(effect_sets)
        )
        hit = self.memo.get(key)
        rounds = lockstep.current()
        if hit is None and rounds is not None:  # a lockstep task: the round's merged call simulates it
            y, u = rounds.submit(lockstep.worker_index(), (self, effect_sets, plants, key))
        elif hit is None:
            y, u = self._simulate(effect_sets, plants)
            self.memo.put(key, (y, u))
        else:
            y, u = hit
        return y.copy(), (u.copy() if want_u and u is not None else None)

    def _simulate(
        self, effect_sets: Sequence[dict[str, float]], plants: Sequence[Plant] | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`run` without the memo: (y, u (closed loop) or None)."""
        return self._finish(effect_sets, self._engine(self.loops(effect_sets, plants), effect_sets))

    @staticmethod
    def run_merged(
        requests: Sequence[tuple[ModelSimulator, Sequence[dict[str, float]], list[Loop]]],
    ) -> list[tuple[np.ndarray, np.ndarray | None]]:
        """Several open-loop :meth:`run` batches (simulators of one record, copies by :meth:`with_plant`;
        each batch's effect sets and its loops, :meth:`loops`) in one call of the engine per kernel group:
        each batch's (y, u). Bit-identical to each batch run alone when they are :meth:`merge_groups`-
        compatible; the output-side effects are applied per batch, as :meth:`run` does."""
        first = requests[0][0]
        loops: list[Loop] = []
        effects: list[dict[str, float]] = []
        for _, eff, lps in requests:
            loops += lps
            effects += list(eff)
        y, u = first._engine(loops, effects)
        out, i = [], 0
        for sim, eff, _ in requests:
            n = len(eff)
            out.append(sim._finish(eff, (y[i : i + n], None if u is None else u[i : i + n])))
            i += n
        return out

    def merge_groups(
        self, effect_sets: Sequence[dict[str, float]], loops: list[Loop]
    ) -> dict[tuple, tuple[str, int]] | None:
        """How a batch's rows fall into the engine's kernel calls -> (the one plant of that kernel call (its
        key) or ``""`` for several plants, its rows). An open loop's kernel calls are (input map, rate
        limit, chain of operators); a closed loop's its chains of operators, each with the sub-step schedule
        of its longest dead time, which merged batches must then share too (it is part of the plant entry).
        Batches give bit-identical rows in one merged call (:meth:`run_merged`) when every kernel call they
        share has the same one plant or several in all of them, and no kernel call, merged or not, has more
        than :data:`~fopidlab.diagnosis.lockstep.MERGE_ROWS` rows: the engine's shared-plant and
        per-candidate-plant paths differ by a few ulps, and so do the lanes of a wide block (from ~40
        candidates a kernel call, the compiled lane loop's wide body), which a fit stopped after a few
        iterations can amplify to per cent.
        A row with Coulomb or Stribeck friction runs in the friction loop's engine call of its
        :func:`~fopidlab.diagnosis.friction.friction_call` (its own groups here).
        None: not mergeable (a sampled controller, one engine call per plant; a kernel call of more rows
        than that; friction on a record too long for that many rows a call)."""
        if not self.mergeable:
            return None
        if self.closed:
            return self._closed_merge_groups(loops)
        plants: dict[tuple, list[str]] = {}
        rubbed = False
        for eff, lp in zip(effect_sets, loops, strict=True):
            base = (float(eff.get("input_map", 0.0)), float(eff.get("rate_limit", math.inf)))
            dip = float(eff.get("stribeck", 0.0)) > 0
            if float(eff.get("friction", 0.0)) > 0 or dip:
                group = (*base, "friction", *friction_call(lp, dip))
                rubbed = True
            else:
                group = (*base, tuple(nl.code for nl in lp.nonlinearities))
            plants.setdefault(group, []).append(plant_key(lp.plant))
        if rubbed and rows_per_call(self.data.n, self.friction_substeps) < lockstep.MERGE_ROWS:
            return None
        if any(len(p) > lockstep.MERGE_ROWS for p in plants.values()):
            return None
        return {g: (p[0] if len(set(p)) == 1 else "", len(p)) for g, p in plants.items()}

    def _closed_merge_groups(self, loops: list[Loop]) -> dict[tuple, tuple[str, int]] | None:
        """:meth:`merge_groups` of a closed-loop batch: (chain of operators) -> (the one plant of that
        kernel call or ``""`` for several, with the call's longest dead time; its rows)."""
        plants: dict[tuple, list[str]] = {}
        longest: dict[tuple, float] = {}
        for lp in loops:
            group = ("closed", tuple(nl.code for nl in lp.nonlinearities))
            plants.setdefault(group, []).append(plant_key(lp.plant))
            longest[group] = max(longest.get(group, 0.0), float(lp.plant.delay))
        if any(len(p) > lockstep.MERGE_ROWS for p in plants.values()):
            return None
        one = {g: p[0] if len(set(p)) == 1 else "" for g, p in plants.items()}
        return {g: (f"{one[g]}|longest {longest[g]!r}", len(p)) for g, p in plants.items()}

    def loops(self, effect_sets: Sequence[dict[str, float]], plants: Sequence[Plant] | None) -> list[Loop]:
        """The extended loop of each effect set, on the nominal plant or its own (``plants``)."""
        loops = []
        shared: dict[str, Plant] = {}  # one object per distinct plant: the engine discretizes each once
        for i, eff in enumerate(effect_sets):
            nominal = self.nominal
            if plants is not None:
                nominal = Loop(engine_plant(plants[i]), nominal.controller, nominal.nonlinearities)
            lp = extended_loop(nominal, eff, gain_in_plant=False)[0]
            lp.plant = shared.setdefault(plant_key(lp.plant), lp.plant)
            loops.append(lp)
        return loops

    def _engine(
        self, loops: list[Loop], effect_sets: Sequence[dict[str, float]]
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The engine's outputs of ``loops`` (open loop: before the output-side effects; closed loop: y and
        u, before the offset)."""
        d = self.data
        if not self.closed:
            assert d.u is not None
            # one engine call per input map (the measured input through it; most sets share the unmapped one)
            by_map: dict[tuple[float, float], list[int]] = {}
            for i, eff in enumerate(effect_sets):
                key = (float(eff.get("input_map", 0.0)), float(eff.get("rate_limit", math.inf)))
                by_map.setdefault(key, []).append(i)
            y_open = np.zeros((len(loops), d.n))
            for idx in by_map.values():
                for seg in d.segments:  # each record from rest
                    y_open[idx, seg] = self._open_segment(
                        [loops[i] for i in idx], [effect_sets[i] for i in idx], d.u[seg]
                    )
            return y_open, None
        assert d.r is not None
        y = np.zeros((len(loops), d.n))
        u = np.zeros((len(loops), d.n))
        for seg, st in self.seg_steps:  # each record from its first reference change, at rest
            i0 = seg.start + st.index
            if self.nominal.controller.sampled:
                yy, uu = self._sampled(loops, seg, st)
            else:
                yy, uu = simulate_closed_loop(loops, d.r[i0 : seg.stop], d.dt, self.settings.substeps)
            y[:, i0 : seg.stop] = yy
            u[:, i0 : seg.stop] = uu
        return y, u

    def _finish(
        self, effect_sets: Sequence[dict[str, float]], raw: tuple[np.ndarray, np.ndarray | None]
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The engine's outputs with the output-side effects (open loop) or the offset (closed loop)."""
        y, u = raw
        if not self.closed:
            return apply_output_effects(effect_sets, y, self.ctx), None
        off = np.asarray([float(e.get("offset", 0.0)) for e in effect_sets])[:, None]
        return y + off, u

    def _open_segment(
        self, loops: list[Loop], effect_sets: list[dict[str, float]], u_meas: np.ndarray
    ) -> np.ndarray:
        """(P, n): one open-loop record through ``loops``, which share one input map and rate limit (applied
        to ``u_meas`` here); the sets with (Coulomb or Stribeck) friction through the friction loop."""
        u = apply_input_effects(effect_sets[0], u_meas, self.ctx)
        y = np.zeros((len(loops), u.size))
        # Coulomb friction needs the plant's output in its input: the engine's closed loop runs it
        fc = [float(e.get("friction", 0.0)) for e in effect_sets]
        dip = [(float(e.get("stribeck", 0.0)), float(e.get("stribeck_velocity", 1.0))) for e in effect_sets]
        rub = [i for i, f in enumerate(fc) if f > 0 or dip[i][0] > 0]
        free = [i for i in range(len(fc)) if i not in set(rub)]
        d = self.data
        if free:
            y[free] = simulate_open_loop([loops[i] for i in free], u, d.dt, self.settings.hold).y
        if rub:
            y[rub] = friction_outputs(
                [loops[i] for i in rub],
                u,
                d.dt,
                [fc[i] for i in rub],
                substeps=self.friction_substeps,
                stribeck=[dip[i] for i in rub],
            )
        return y

    @property
    def mergeable(self) -> bool:
        """Whether this record's batches can share engine calls (:meth:`merge_groups`): all but a sampled
        controller's closed loop, which runs one engine call per plant (:meth:`_sampled`)."""
        return not (self.closed and self.nominal.controller.sampled)

    @property
    def friction_substeps(self) -> int:
        """Sub-steps per sample of the friction loop: :data:`FRICTION_SUBSTEPS` (its stick phase chatters
        by ~Fc h |g| per sub-step h, :func:`fopidlab.diagnosis.fit.friction_chatter`; one engine call for
        every friction candidate, so the finer step is cheap) on records of up to
        :data:`FRICTION_FINE_SAMPLES` samples; ``substeps`` on longer ones, whose candidates' engine runs
        would otherwise pass the engine's record limit (25,000 samples x 40 x 32 candidates)."""
        fine = FRICTION_SUBSTEPS if self.data.n <= FRICTION_FINE_SAMPLES else 0
        return max(self.settings.substeps, fine)

    def _sampled(self, loops: list[Loop], seg: slice, st: StepInfo) -> tuple[np.ndarray, np.ndarray]:
        """A sampled (discrete-time) controller: :func:`fopidlab.sim.engine.simulate` (its sampled kernel),
        one call per plant variant, the nonlinearity parameters batched, on the record ``seg`` (its first
        reference change ``st``). Its reference is one step."""
        d = self.data
        if st.n_changes > (0 if st.index == 0 else 1):
            raise ConfigError(
                f"{d.source}: the reference changes {st.n_changes} times; with a sampled controller the "
                "closed-loop diagnosis simulates a single reference step"
            )
        i0 = seg.start + st.index
        n_after = seg.stop - i0
        h = d.dt / self.settings.substeps
        settings = SimulationSettings(
            t_final=(n_after - 1) * d.dt, dt=h, reference="step", amplitude=st.amplitude
        )
        P = len(loops)
        y = np.zeros((P, n_after))
        u = np.zeros((P, n_after))
        for idx, out in simulate_variants(loops, settings, full=True):
            tt = d.t[i0 : seg.stop] - d.t[i0]
            pos = np.searchsorted(out.t_rec, tt - 1e-6 * h)
            pos = np.clip(pos, 0, out.t_rec.size - 1)
            yy = out.y_rec[:, pos]
            yy = np.where((out.status != 0)[:, None], np.nan, yy)
            y[idx] = yy
            if out.u_rec is not None:
                u[idx] = out.u_rec[:, pos]
        return y, u
