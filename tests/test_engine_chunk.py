"""The kernel's chunked step (fopidlab/sim/kernel_chunk.py) against its plain step, bit for bit.

A block of at least CHUNK_MIN_LANES live lanes of a controller with many real modes (the FOPID's Oustaloup
modes) runs its steps in chunks; a smaller block runs the plain step. A candidate's result depends on
nothing but itself, so the same population simulated in one block of 60 (chunked) and in two blocks of 30
(plain) must give the same bits -- the independent computation here is the plain step of the same kernel.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fopidlab.models.controllers import FOPID
from fopidlab.models.nonlinearities import Backlash, Saturation
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import EarlyStop, Excitation, Loop, Signal, SimulationSettings, simulate
from fopidlab.sim.kernel_chunk import CHUNK_MIN_LANES, CHUNK_MIN_MODES

P = 60


def _arrays(out: object) -> dict[str, np.ndarray]:
    return {
        f.name: getattr(out, f.name)
        for f in dataclasses.fields(out)  # type: ignore[arg-type]
        if isinstance(getattr(out, f.name), np.ndarray)
    }


def _loop(chain: str, derivative_on: str) -> Loop:
    nls = [Backlash(H=0.05, k=1.0)]
    if chain == "saturation":
        nls = [Saturation(lower=-20.0, upper=20.0), *nls]
    return Loop(
        plant=DcMotorPlant(), controller=FOPID(N_F=1000.0, derivative_on=derivative_on), nonlinearities=nls
    )


@pytest.mark.parametrize(
    ("chain", "derivative_on", "inputs", "stop"),
    [
        ("backlash", "error", "step", False),
        ("saturation", "measurement", "disturbances", False),
        ("backlash", "error", "step", True),
    ],
)
def test_chunked_block_equals_plain_blocks(chain: str, derivative_on: str, inputs: str, stop: bool) -> None:
    assert 30 < CHUNK_MIN_LANES <= P  # one block of 60 chunks, blocks of 30 do not
    rng = np.random.default_rng(7)
    thetas = rng.uniform([0, 0, 0, 0, 0], [75, 75, 75, 2, 2], (P, 5))
    loop = _loop(chain, derivative_on)
    assert loop.controller.population_modes(thetas).poles.shape[1] >= CHUNK_MIN_MODES
    # substeps: one start stage for every candidate, so that the 60 share one kernel call (one block)
    s = SimulationSettings(t_final=2.0, substeps=4)
    kw: dict[str, object] = {}
    if inputs == "disturbances":  # events (a d_y step restarts the sub-steps), d_u through the plant
        kw["excitation"] = Excitation(
            r=Signal.step(1.0), d_u=Signal.step(0.3, at=0.7), d_y=Signal.step(-0.2, at=1.3)
        )
    if stop:  # early stop freezes lanes and compacts the block below CHUNK_MIN_LANES mid-run
        full = simulate(loop, thetas, s)
        kw["early_stop"] = EarlyStop((0.0, 1.0, 0.0, 0.0), np.quantile(full.iae, 0.5) * np.ones(P))
    one = _arrays(simulate(loop, thetas, s, block=P, **kw))
    two = _arrays(simulate(loop, thetas, s, block=P // 2, **kw))
    assert one.keys() == two.keys()
    live = one["status"] == 0  # (a stopped candidate's record after its stop depends on when its block
    for name in one:  # compacts, i.e. on its block-mates: its costs and status do not)
        a, b = one[name], two[name]
        if name == "y_rec":
            a, b = a[live], b[live]
        assert a.tobytes() == b.tobytes(), name
    if stop:
        assert 0 < np.count_nonzero(one["status"] == -1) < P
