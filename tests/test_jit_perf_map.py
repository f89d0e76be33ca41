"""benchmarks/jit_perf_map.py: the perf map's names; a captured kernel call replays to the same bits."""

from __future__ import annotations

import numpy as np

from benchmarks.jit_perf_map import kernel_calls_recorded, short_name
from fopidlab.models.nonlinearities import DeadZone
from fopidlab.models.plants import DcMotorPlant
from fopidlab.sim.engine import Loop, simulate_open_loop
from fopidlab.sim.kernel import kernel_for_codes


def test_short_name_is_module_and_function():
    """numba's mangled names (``_ZN`` + length-prefixed components, ``__<uid>`` on the function's own) read as
    ``module:function``; what is not numba's passes through."""
    stem = "_ZN8fopidlab3sim12kernel_steps26_plant_step3__7ef16ffc2282B4v186B74c8tJTIeFIjx"
    assert short_name(stem + "5ArrayIdLi2E1A7mutable") == "kernel_steps:_plant_step3"
    assert short_name("cfunc._ZN8fopidlab3sim6kernel21_kernel__7ef16ffc2282B3v11") == "kernel:_kernel"
    assert short_name("_ZN7cpython8fopidlab3sim6kernel21_kernel__7ef16ffc2282B3v11") == "kernel:_kernel"
    assert short_name("NRT_decref") == "NRT_decref"


def test_a_recorded_call_replays_to_the_same_record():
    """The capture keeps a copy of each call's arguments taken before the call (the kernel writes its output
    arrays in place): replaying the copy rewrites the same record bits, here an open loop with a dead zone."""
    u = np.repeat(np.random.default_rng(0).uniform(-1.0, 1.0, 20), 10)
    loop = Loop(DcMotorPlant(delay=0.25), nonlinearities=[DeadZone(width=0.2)])
    calls: list[tuple] = []
    with kernel_calls_recorded(calls):
        y = simulate_open_loop([loop], u, 0.1, "zoh").y[0]
    assert len(calls) == 1
    args = calls[0]
    rec_y = args[29]  # (the kernel's record of y, steps x candidates; zero before the call)
    assert not rec_y.any()
    kernel_for_codes(args[19])(*args)
    np.testing.assert_array_equal(rec_y[:, 0], y)
    assert np.abs(y).max() > 0.1  # (the record is not trivially zero)
