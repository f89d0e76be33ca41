"""The kernel's inputs that do not depend on the controller gains, memoized per loop structure.

A tuning study calls :func:`fopidlab.sim.engine.simulate` thousands of times on one loop, one excitation and
one set of settings; only the candidates' gains change. What the kernel reads besides the controller modes
-- the segment plan and its arrays, the record's shape, the plant matrices at every level, the steady-state
control, the nonlinearity chain's parameters, the divergence bound, the noise samples -- was rebuilt in
every call (about half of a PID tuning call's Python setup, ~1 ms of ~2). Here each part is built once per
content key (the signals' and plants' arrays as bytes, the chain's parameters, the settings' fields) and
kept in a small LRU; a key that misses builds exactly what the engine built before (the same functions on
the same inputs), so a cached call's results are bit-identical to an uncached one's.

Three caches, so that a call whose plants change (a model fit: new plant parameters every call) still finds
its signals and chain: :func:`signal_plan` (excitation, level, dead time, settings), :func:`plant_plan` (the
plants' matrices and u_ss) and :func:`chain_plan` (the nonlinearity parameters).

The kernel writes into some of its inputs (the chain state ``nls``, and under early stop's compaction the
per-lane parameters and u_ss, through views of its arguments when a call is one block): those come back as
fresh copies in every call; the others are shared between calls and marked read-only here only where the
kernel never receives them (numba types a read-only array differently: it would compile another kernel).
"""

from __future__ import annotations

import itertools
import math
import operator
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from fopidlab.errors import ConfigError
from fopidlab.models.nonlinearities import N_PARAMS, Nonlinearity
from fopidlab.models.plants import Plant
from fopidlab.sim.excitation import Excitation, Signal
from fopidlab.sim.loop import divergence_bound
from fopidlab.sim.packing import (
    _contig,
    _plant_arrays,
    _reference_at,
    _tf_state_space,
    plant_dc_inverse,
    segment_plan,
)

if TYPE_CHECKING:
    from fopidlab.sim.loop import SimulationSettings

T = TypeVar("T")

#: entries per cache (a study asks for a few structures; a model fit's plants recur across its calls)
CACHE_SIZE = 64
#: bytes of arrays per cache: a plan of 1000 per-candidate fractional plants (~30 states, 6 levels) holds
#: ~40 MB, and a long horizon's noise samples as much; a plan larger than this is built and not kept
CACHE_BYTES = 128 << 20


def _nbytes(value: Any) -> int:
    """The arrays' bytes of a plan (its dataclass fields)."""
    fields = getattr(value, "__dataclass_fields__", {})
    return sum(getattr(value, f).nbytes for f in fields if isinstance(getattr(value, f), np.ndarray))


class _Lru:
    """A small least-recently-used map, bounded in entries and in bytes (``functools.lru_cache`` hashes its
    arguments: here the key is built by the caller, who then builds the value only on a miss)."""

    def __init__(self, size: int, max_bytes: int = CACHE_BYTES) -> None:
        self.size = size
        self.max_bytes = max_bytes
        self.data: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self.bytes = 0
        self.hits = 0
        self.misses = 0

    def get(self, key: Hashable, build: Callable[[], T]) -> T:
        try:
            value, _ = self.data[key]
        except KeyError:
            self.misses += 1
            value = build()
            size = _nbytes(value)
            if size <= self.max_bytes:
                self.data[key] = (value, size)
                self.bytes += size
                while self.data and (len(self.data) > self.size or self.bytes > self.max_bytes):
                    _, (_, old) = self.data.popitem(last=False)
                    self.bytes -= old
            return value
        self.hits += 1
        try:
            self.data.move_to_end(key)
        except KeyError:  # (evicted meanwhile by another thread: the value is still valid)
            pass
        return value

    def clear(self) -> None:
        self.data.clear()
        self.bytes = 0


_SIGNALS = _Lru(CACHE_SIZE)
_PLANTS = _Lru(CACHE_SIZE)
_CHAINS = _Lru(CACHE_SIZE)


def clear_plans() -> None:
    """Forget every memoized plan (tests; a plug-in re-registered under another code)."""
    for c in (_SIGNALS, _PLANTS, _CHAINS):
        c.clear()
    _FACTS.clear()


_STEPS: dict[tuple[str, float], Excitation] = {}


def settings_excitation(s: SimulationSettings) -> Excitation:
    """``s.excitation()``, the default step (or zero reference) shared between calls: building its signals
    was a tenth of a tuning call's setup. (The engine only reads it; frozen, like its signals.)"""
    if s.inputs is not None:
        return s.inputs
    key = (s.reference, float(s.amplitude))
    exc = _STEPS.get(key)
    if exc is None:
        if len(_STEPS) >= CACHE_SIZE:
            _STEPS.clear()
        exc = _STEPS[key] = s.excitation()
    return exc


def _signal_key(sig: Signal) -> tuple:
    slopes = None if sig.slopes is None else np.asarray(sig.slopes, dtype=float).tobytes()
    times, values = np.asarray(sig.times, dtype=float), np.asarray(sig.values, dtype=float)
    return times.tobytes(), values.tobytes(), float(sig.initial), slopes


def excitation_key(exc: Excitation) -> tuple:
    """What of an excitation the kernel's inputs depend on: its signals and its noise (std, seed)."""
    noise = None if exc.noise is None else repr(exc.noise)
    return (*(_signal_key(sig) for sig in (exc.r, exc.d_u, exc.d_y)), noise)


@dataclass(frozen=True)
class SignalPlan:
    """The segment plan of an excitation as the kernel's arrays, and the record's shape."""

    lv_M: np.ndarray  # (nlv,) sub-steps per dt of each level, finest first
    hs: tuple[float, ...]  # each level's step
    seg_lv: np.ndarray  # per segment: its level's index, steps of dt, r, d_u, d_y, r's slope, r's jump
    seg_n: np.ndarray
    seg_r: np.ndarray
    seg_du: np.ndarray
    seg_dy: np.ndarray
    seg_rs: np.ndarray
    seg_rj: np.ndarray
    full: bool  # every sample recorded (``full`` or ``record_dt``)
    stride: int
    n_rec: int
    r_final: float
    div_limit: float
    noise: np.ndarray  # n(k dt), empty: none
    t_change: float
    r_before: float
    single: bool
    r_rec: np.ndarray | None  # the reference at the record's samples (None for a single step)
    dt: float

    def t_rec(self) -> np.ndarray:
        return np.arange(self.n_rec) * self.stride * self.dt


def _settings_key(s: SimulationSettings) -> tuple:
    return (float(s.t_final), float(s.dt), int(s.substeps), int(s.record_points), float(s.divergence_limit),
            None if s.record_dt is None else float(s.record_dt))  # fmt: skip


def signal_plan(exc: Excitation, level: int, delay: float, s: SimulationSettings, full: bool) -> SignalPlan:
    """:class:`SignalPlan` of an excitation for a group's start level and largest dead time, memoized."""
    key = (excitation_key(exc), int(level), float(delay), _settings_key(s), bool(full))
    return _SIGNALS.get(key, lambda: _build_signal_plan(exc, level, delay, s, full))


def _build_signal_plan(
    exc: Excitation, level: int, delay: float, s: SimulationSettings, full: bool
) -> SignalPlan:
    n_coarse_total = int(round(s.t_final / s.dt))
    try:
        segments = segment_plan(exc, level, delay, s)
    except ValueError as exc_err:
        raise ConfigError(f"simulation: {exc_err}") from None
    lv_M = sorted({seg[0] for seg in segments}, key=lambda M: -M)
    lv_index = {M: i for i, M in enumerate(lv_M)}
    if s.record_dt is not None:
        stride = int(round(s.record_dt / s.dt))
        if stride < 1 or abs(stride * s.dt - s.record_dt) > 1e-9 * s.record_dt:
            raise ConfigError(f"simulation.record_dt must be a multiple of dt, got {s.record_dt!r}")
        full = True
    else:
        stride = 1 if full else max(1, int(math.ceil(n_coarse_total / s.record_points)))
    n_rec = n_coarse_total // stride + 1
    r_pieces = exc.r.pieces_on_grid(s.dt, n_coarse_total)
    r_final = float(_reference_at(r_pieces, np.array([n_coarse_total]), s.dt)[0])
    seg = np.array([[lv_index[M], n] for M, n, *_ in segments], dtype=np.int64)
    vals = np.array([sg[2:] for sg in segments], dtype=float)  # r, d_u, d_y, r's slope, r's jump
    noise = exc.noise.samples(n_coarse_total + 2) if exc.noise is not None else np.zeros(0)
    t_change, r_before = exc.reference_change()
    single = exc.is_single_step
    r_rec = None if single else _reference_at(r_pieces, np.arange(n_rec) * stride, s.dt)
    return SignalPlan(
        lv_M=np.array(lv_M, dtype=np.int64), hs=tuple(s.dt / M for M in lv_M),
        seg_lv=np.ascontiguousarray(seg[:, 0]), seg_n=np.ascontiguousarray(seg[:, 1]),
        seg_r=_contig(vals[:, 0]), seg_du=_contig(vals[:, 1]), seg_dy=_contig(vals[:, 2]),
        seg_rs=_contig(vals[:, 3]), seg_rj=_contig(vals[:, 4]),
        full=bool(full), stride=int(stride), n_rec=int(n_rec), r_final=r_final,
        div_limit=divergence_bound(s, exc), noise=_contig(noise), t_change=float(t_change),
        r_before=float(r_before), single=bool(single), r_rec=r_rec, dt=float(s.dt),
    )  # fmt: skip


@dataclass(frozen=True)
class PlantPlan:
    """The plant arrays of :func:`~fopidlab.sim.packing._plant_arrays` (contiguous) and 1/G(0) per
    candidate (P_pad,), for u_ss."""

    Phi: np.ndarray
    G0: np.ndarray
    G1: np.ndarray
    Cp: np.ndarray
    Dp: np.ndarray
    xp0: np.ndarray
    Lp: np.ndarray
    dc_inverse: np.ndarray  # (1,) shared, else (P_pad,)
    P_pad: int

    def steady_control(self, r_final: float, exc: Excitation, t_final: float, P: int) -> np.ndarray:
        """:func:`~fopidlab.sim.packing.steady_control`, padded to P_pad with zeros (a fresh array: the
        kernel may move its lanes)."""
        du = float(exc.d_u.at(t_final))
        dy = float(exc.d_y.at(t_final))
        uss = np.zeros(self.P_pad)
        out = (r_final - dy) * self.dc_inverse[:P] - du
        uss[:P] = out
        return uss


def _plant_facts(p: Plant) -> tuple[tuple[np.ndarray, ...], float, bool]:
    """(:func:`~fopidlab.sim.packing.plant_state_space`, :func:`~fopidlab.sim.packing.plant_dc_inverse`) of
    a plant from one call of its ``transfer_function``, and whether the plant may be memoized by value: its
    transfer function and state space finite (coefficients that overflowed or divided by zero raised numpy's
    warnings computing them), monic, with a numerator that tf2ss does not trim (it warns of badly
    conditioned coefficients where the leading one is within 1e-14 of 0: such a plant goes through the state
    space's memo in every call, as before, so that it warns whenever that computes it)."""
    if type(p).state_space is not Plant.state_space:
        return p.state_space(), plant_dc_inverse(p), False
    num, den = p.transfer_function()
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    space = _tf_state_space(num.shape, num.tobytes(), den.shape, den.tobytes())
    n0 = float(num[-1]) if len(num) else 0.0
    d0 = float(den[-1]) if len(den) else 0.0
    clean = bool(
        num.ndim == 1 and den.ndim == 1 and num.size and den.size and den[0] == 1.0 and abs(num[0]) > 1e-14
        and np.isfinite(num).all() and np.isfinite(den).all() and all(np.isfinite(x).all() for x in space)
    )  # fmt: skip
    return space, (0.0 if n0 == 0.0 or d0 == 0.0 else d0 / n0), clean


#: value key -> (state space, 1/G(0), biproper) of the plants :func:`_plant_facts` found clean
_FACTS: dict[tuple[type, bytes | None], tuple[tuple[np.ndarray, ...], float, bool]] = {}
#: entries of :data:`_FACTS` (a few robust families or record fits; cleared when full)
FACTS_SIZE = 8192


def plants_facts(
    plants: Sequence[Plant],
) -> tuple[dict[int, tuple], dict[int, float], dict[int, Hashable], list[int]]:
    """By ``id`` for the distinct plant objects ``plants``: their state spaces and 1/G(0)
    (:func:`_plant_facts`), for the plants whose class has :meth:`~fopidlab.models.plants.Plant.value_keys`
    their value keys (type, bytes; for :func:`plant_plan`),
    and the ids of the biproper plants (D != 0), in order. A value key seen before gives its plant's facts
    without computing them. Only under numpy's default underflow handling ("ignore"): otherwise every
    plant's transfer function is computed, as it may warn or raise."""
    ids = list(map(id, plants))
    keys: list[Any]
    by_value = np.geterr()["under"] == "ignore"
    types: set[type[Plant]] = set(map(type, plants))
    values = next(iter(types)).value_keys(plants) if len(types) == 1 and by_value else None
    if values is not None:  # one plant type (a family): its values in one pass, then one lookup each
        keys = list(zip(itertools.repeat(type(plants[0])), values))
        hits: list[Any] = list(map(_FACTS.get, keys))
        if None not in hits:  # every value seen before (a family re-used, or rebuilt with the same values)
            return (dict(zip(ids, map(operator.itemgetter(0), hits), strict=True)),
                    dict(zip(ids, map(operator.itemgetter(1), hits), strict=True)),
                    dict(zip(ids, keys, strict=True)),
                    list(itertools.compress(ids, map(operator.itemgetter(2), hits))))  # fmt: skip
    else:
        keys = [_value_key(p) if by_value else None for p in plants]
    spaces: dict[int, tuple] = {}
    inverses: dict[int, float] = {}
    by_id: dict[int, Hashable] = {}
    biproper: list[int] = []
    for pid, p, key in zip(ids, plants, keys, strict=True):
        hit = None if key is None or key[1] is None else _FACTS.get(key)
        if hit is None:
            space, inv, clean = _plant_facts(p)
            D = space[3]
            hit = (space, inv, bool(D.size and float(D.ravel()[0]) != 0.0))
            if key is not None and key[1] is not None and clean:
                if len(_FACTS) >= FACTS_SIZE:
                    _FACTS.clear()
                _FACTS[key] = hit
                by_id[pid] = key
        else:
            by_id[pid] = key
        spaces[pid], inverses[pid], bp = hit
        if bp:
            biproper.append(pid)
    return spaces, inverses, by_id, biproper


def _value_key(p: Plant) -> tuple[type, bytes | None] | None:
    """A plant's value key (type, bytes of its values), or None (its class has no value keys)."""
    values = type(p).value_keys([p])
    return None if values is None else (type(p), values[0])


def _plant_key(p: Plant, space: tuple, dc_inverse: float, y0: float) -> tuple:
    A, B, C, D = space
    init = np.asarray(p.initial_state(y0), dtype=float).tobytes() if y0 else b""
    return (type(p), A.shape, A.tobytes(), B.tobytes(), C.tobytes(), D.tobytes(), float(p.delay),
            dc_inverse, init)  # fmt: skip


def plant_plan(
    plants: Sequence[Plant], spaces: dict[int, tuple], hs: Sequence[float], y0: float, P_pad: int,
    dc_inverses: dict[int, float] | None = None, value_keys: dict[int, Hashable] | None = None,
) -> PlantPlan:  # fmt: skip
    """The plant arrays at the levels ``hs`` for a shared plant (``plants`` of length 1) or one per
    candidate, memoized by the plants' content (their state spaces, dead times, DC gains, initial state).
    ``spaces``, ``dc_inverses``: by ``id``, what :func:`plants_facts` gave (``dc_inverses`` None: computed);
    ``value_keys``: by ``id``, the value keys of :func:`plants_facts`, which stand for the content key (a
    value key is a 2-tuple, a content key a 9-tuple: the two never compare equal)."""
    ids = list(map(id, plants))
    if dc_inverses is None:
        dc_inverses = {pid: plant_dc_inverse(p) for pid, p in dict(zip(ids, plants, strict=True)).items()}
    if value_keys is not None and all(map(value_keys.__contains__, ids)):
        plant_keys = tuple(map(value_keys.__getitem__, ids))
    else:
        by_id: dict[int, Hashable] = {}
        for pid, p in zip(ids, plants, strict=True):
            if pid not in by_id:
                vk = None if value_keys is None else value_keys.get(pid)
                by_id[pid] = vk if vk is not None else _plant_key(p, spaces[pid], dc_inverses[pid], y0)
        plant_keys = tuple(map(by_id.__getitem__, ids))
    key = (plant_keys, tuple(float(h) for h in hs), float(y0), int(P_pad))
    inverses = dc_inverses
    return _PLANTS.get(key, lambda: _build_plant_plan(plants, spaces, hs, y0, P_pad, inverses))


def _build_plant_plan(
    plants: Sequence[Plant], spaces: dict[int, tuple], hs: Sequence[float], y0: float, P_pad: int,
    inverses: dict[int, float],
) -> PlantPlan:  # fmt: skip
    arrays = _plant_arrays(list(plants), list(hs), y0, P_pad, spaces)
    inv = np.zeros(P_pad if len(plants) > 1 else 1)
    inv[: len(plants)] = [inverses[id(p)] for p in plants]
    Phi, G0, G1, Cp, Dp, xp0, Lp = (_contig(x) for x in arrays)
    return PlantPlan(Phi, G0, G1, Cp, Dp, xp0, Lp, inv, int(P_pad))


@dataclass(frozen=True)
class ChainPlan:
    """The chain's codes (S,) and, per stage and candidate, its parameters (S, N_PARAMS, P_pad) and initial
    state (S, P_pad): :meth:`arrays` hands out copies (the kernel writes into them)."""

    codes: np.ndarray
    prm: np.ndarray
    nls0: np.ndarray

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.prm.copy(), self.nls0.copy()


def _chain_key(ch: Sequence[Nonlinearity]) -> tuple:
    return tuple((type(nl), int(nl.code), np.asarray(nl.params(), dtype=float).tobytes(),
                  float(nl.initial_state())) for nl in ch)  # fmt: skip


def chain_plan(chains: Sequence[Sequence[Nonlinearity]], P_pad: int) -> ChainPlan:
    """The chain arrays for one chain shared by the group or one chain per candidate (the same operators,
    their own parameters), memoized by the chains' codes, parameters and initial states."""
    key = (tuple(_chain_key(ch) for ch in chains), int(P_pad))
    return _CHAINS.get(key, lambda: _build_chain_plan(chains, P_pad))


def _build_chain_plan(chains: Sequence[Sequence[Nonlinearity]], P_pad: int) -> ChainPlan:
    S = len(chains[0])
    codes = np.array([nl.code for nl in chains[0]], dtype=np.int64)
    prm = np.zeros((S, N_PARAMS, P_pad))
    nls0 = np.zeros((S, P_pad))
    for i in range(S):
        prm[i] = np.array([ch[i].params() for ch in chains]).T[
            :, np.minimum(np.arange(P_pad), len(chains) - 1)
        ]
        nls0[i] = np.array([ch[i].initial_state() for ch in chains])[
            np.minimum(np.arange(P_pad), len(chains) - 1)
        ]
    return ChainPlan(codes, prm, nls0)
