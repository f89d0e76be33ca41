"""The simulation kernel is compiled once per clone (Makefile's install step): an input the suite or a user
passes must not add a kernel signature, each of which numba compiles anew (~30 s CPU). Found by the test
suite's timings (issue 19 item 5): a read-only measured input (``identify`` reads its record into a read-only
array) compiled the open-loop kernel a second time inside ``make test``."""

import numpy as np

from fopidlab.models.plants import TransferFunctionPlant
from fopidlab.sim.engine import Loop, simulate_open_loop
from fopidlab.sim.kernel import kernel_for_codes


def test_a_read_only_open_loop_input_adds_no_kernel_signature():
    loop = Loop(TransferFunctionPlant([2.0], [3.0, 1.0], delay=0.15))
    u = (np.arange(60) >= 5).astype(float)
    ref = simulate_open_loop([loop], u, 0.1, "zoh").y
    kernel = kernel_for_codes(np.zeros(0, dtype=np.int64))
    n = len(kernel.signatures)
    u.setflags(write=False)
    got = simulate_open_loop([loop], u, 0.1, "zoh").y
    assert len(kernel.signatures) == n, kernel.signatures[n:]
    assert got.tobytes() == ref.tobytes()
    # the reference computed here: 2 (1 - exp(-t'/3)) for t' = t - 0.5 - 0.15 > 0 (exact for a held step)
    t = np.arange(60) * 0.1 - 0.65
    np.testing.assert_allclose(got[0], np.where(t > 0, 2.0 * (1.0 - np.exp(-np.maximum(t, 0) / 3.0)), 0.0),
                               atol=1e-12)  # fmt: skip
