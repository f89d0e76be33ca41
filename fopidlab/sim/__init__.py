"""The simulation engine (one compiled kernel for every loop: :mod:`fopidlab.sim.kernel`).

Importing any part of it keeps the C allocator's freed blocks for the engine's next calls
(:func:`fopidlab.memory.keep_freed_memory`: without it a tuning study spends ~5 % of its CPU time faulting in
fresh pages, docs/performance.md, round 13).
"""

from fopidlab.memory import keep_freed_memory

keep_freed_memory()
