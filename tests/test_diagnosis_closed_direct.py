"""Closed-loop records (issue 18, items 2-4 on kind "closed"): the plant-side mechanisms, the static maps
and several records. A closed-loop record with the measured controller output is diagnosed *directly*
(``diagnose.closed_loop: direct``, :mod:`fopidlab.diagnosis.direct`: the plant driven by the measured u);
several closed-loop records are replayed each from its own first reference change. The records are
simulated without the engine (:func:`benchmarks.diagnosis_sweep.closed_stage_oracle`): a digital PI
(sampled at dt, its output held) around the plant, integrated by explicit Euler at dt / 400 with the
textbook stick rule for Coulomb friction."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.diagnosis_sweep import STAGE_B, STAGE_KI, STAGE_KP, STAGE_M, closed_stage_oracle
from fopidlab.diagnosis import diagnose
from fopidlab.diagnosis.data import Data, combine_records
from fopidlab.diagnosis.replay import ModelSimulator
from fopidlab.diagnosis.settings import DiagnosisSettings, RefitSettings
from fopidlab.errors import ConfigError
from fopidlab.models.controllers import PID
from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop

# the stage and its digital PI, simulated without the engine: one definition, shared with the sweep
KP, KI = STAGE_KP, STAGE_KI
closed_stage = closed_stage_oracle


def _staircase(rng: np.random.Generator, n: int, hold: int, amp: float) -> np.ndarray:
    r = np.repeat(rng.uniform(-amp, amp, -(-n // hold)), hold)[:n]
    r[:5] = 0.0  # at rest before the first reference change
    return r


def _closed(r: np.ndarray, u: np.ndarray | None, y: np.ndarray, dt: float, src: str) -> Data:
    return Data(t=np.arange(r.size) * dt, y=y, u=u, r=r, dt=dt, kind="closed", y_offset=0.0, u_offset=0.0,
                source=src)  # fmt: skip


NOMINAL = Loop(TransferFunctionPlant(num=[1.0], den=[STAGE_M, STAGE_B]), PID(kp=KP, ki=KI))


@pytest.mark.parametrize("seed,noise", [(1, 0.01), (2, 0.03)])
def test_friction_in_a_closed_loop_is_named_directly(seed, noise):
    """A PI velocity loop around the friction stage (Coulomb Fc in [0.6, 1.2], 300 samples at dt 0.1 s, a
    reference staircase in [-2, 2], noise 1 % / 3 % fed back): replayed as a loop the friction has no place
    (not tried, and the note says how to try it); diagnosed directly from the measured controller output,
    friction is named and Fc recovered within 10 %."""
    rng = np.random.default_rng(40 + seed)
    dt, n = 0.1, 300
    fc = float(rng.uniform(0.6, 1.2))
    r = _staircase(rng, n, 30, 2.0)
    u, y = closed_stage(r, dt, rng, noise, fc=fc)
    data = _closed(r, u, y, dt, f"closed_friction/{seed}")
    names = ("friction", "gain", "dead_zone", "backlash")
    d = diagnose(NOMINAL, data, DiagnosisSettings(extensions=names, refit=RefitSettings(enabled=False),
                                                  closed_loop="direct"))  # fmt: skip
    assert d.verdict == "cause" and set(d.parameters) == {"friction"}, d.steps
    assert abs(d.parameters["friction"] / fc - 1.0) <= 0.10
    assert d.steps[0].startswith("closed-loop record diagnosed directly")
    assert d.data.kind == "open" and d.retune is None
    short = DiagnosisSettings(extensions=("friction", "gain"), refit=RefitSettings(enabled=False))
    loop = diagnose(NOMINAL, data, short)
    assert "friction" not in loop.parameters
    assert any(s.startswith("not tried: friction") and "closed_loop: direct" in s for s in loop.steps)


def test_static_map_of_a_closed_loop_record_directly():
    """A PI loop around 1 / (2 s + 0.5) with a dead zone of half-width 0.8 between the controller and the
    plant (noise 1 %): diagnosed directly, the Hammerstein map of the measured controller output resembles a
    dead zone, and the dead-zone candidate reaches 90 % of the map's held-out gain, its width within 10 %.
    A closed-loop record without the controller output cannot be diagnosed directly (one line)."""
    rng = np.random.default_rng(5)
    dt, n = 0.1, 400
    r = _staircase(rng, n, 25, 2.0)
    u, y = closed_stage(r, dt, rng, 0.01, dead_zone=0.8)
    data = _closed(r, u, y, dt, "closed_dz")
    s = DiagnosisSettings(extensions=("dead_zone", "gain"), refit=RefitSettings(enabled=False),
                          closed_loop="direct")  # fmt: skip
    d = diagnose(NOMINAL, data, s)
    ham = next(m for m in d.static_map["maps"] if m["side"] == "input")
    assert ham["resembles"] == "dead zone", ham["resemblance_r2"]
    ex = d.static_map["explained"]
    assert ex["named_effect"] == "dead_zone" and ex["fraction"] >= 0.9, ex
    assert abs(d.parameters["dead_zone"] / 0.8 - 1.0) <= 0.10
    with pytest.raises(ConfigError, match="closed_loop: direct needs the measured controller output"):
        diagnose(NOMINAL, _closed(r, None, y, dt, "no_u"), s)


def test_several_closed_loop_records_each_from_its_own_reference_change():
    """Two closed-loop records of the PI loop (200 + 150 samples) combined: the replay of each is its own
    from its first reference change at rest (equal to the record replayed alone: the second does not
    inherit the first one's final state), the fit is the first record and the held-out the second. With a
    Coulomb friction of 0.9 hidden in both, the direct diagnosis of the combined records names it within
    10 % and scores it on the second record alone."""
    rng = np.random.default_rng(9)
    dt = 0.1
    recs = []
    for i, n in enumerate((200, 150)):
        r = _staircase(rng, n, 25, 2.0)
        u, y = closed_stage(r, dt, rng, 0.01, fc=0.9)
        recs.append(_closed(r, u, y, dt, f"rec{i}.csv"))
    both = combine_records(recs)
    assert both.kind == "closed" and both.starts == (0, 200) and both.r is not None and both.u is not None
    s = DiagnosisSettings(extensions=("friction", "gain"), refit=RefitSettings(enabled=False))
    y_both = ModelSimulator(NOMINAL, both, s).run([{"gain": 1.3}])[0][0]
    y_each = [ModelSimulator(NOMINAL, d, s).run([{"gain": 1.3}])[0][0] for d in recs]
    np.testing.assert_allclose(y_both, np.concatenate(y_each), rtol=0, atol=1e-9 * np.ptp(y_both))
    direct = DiagnosisSettings(extensions=("friction", "gain"), refit=RefitSettings(enabled=False),
                               closed_loop="direct")  # fmt: skip
    d = diagnose(NOMINAL, both, direct)
    assert d.verdict == "cause" and set(d.parameters) == {"friction"}, d.steps
    assert abs(d.parameters["friction"] / 0.9 - 1.0) <= 0.10
    assert d.hold_mask.sum() == 150 and not d.hold_mask[:200].any()
