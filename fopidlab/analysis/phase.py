"""The readable phase of a frequency response (:func:`display_phase`), pure numpy, below every layer that
draws a Bode plot (:mod:`fopidlab.frequency` re-exports it; :mod:`fopidlab.analysis.loop_analysis_plots`
uses it).

Why a phase of its own: a dead time adds ``-w L`` to the phase without bound, so a fully unwrapped phase of
the DC servo with L = 0.01 s reaches -9000 deg at 10^4 rad/s and flattens everything else on the plot.
:func:`display_phase` unwraps the delay-free part (whose phase a rational or fractional loop keeps within a
few quarter turns), adds the delay's lag, and folds the sum back by whole turns wherever it falls more than
one turn below the delay-free part's lowest phase: the curve stays continuous as long as a turn of lag has
not accumulated, then wraps, so the margins' region reads as on a textbook Bode plot and the tail stays in
the picture.
"""

from __future__ import annotations

import numpy as np

__all__ = ["display_phase"]


def display_phase(w: np.ndarray, values: np.ndarray, delay: float = 0.0) -> np.ndarray:
    """The phase in degrees, unwrapped, the delay's lag folded back by whole turns beyond one turn (module
    docstring).

    Parameters
    ----------
    w : array
        Frequencies, rad/s, increasing.
    values : array of complex
        The response at ``w`` (including the delay factor ``exp(-j w delay)``).
    delay : float
        The dead time in ``values``, s (0: none).

    Returns
    -------
    array
        The phase, degrees; the delay-free part starts in (-270, 90] deg.
    """
    w = np.asarray(w, dtype=float)
    z = np.asarray(values, dtype=complex) * np.exp(1j * w * delay)
    base = np.degrees(np.unwrap(np.angle(z)))
    if base.size:
        base = base - 360.0 * np.ceil((base[0] - 90.0) / 360.0)  # the start in (-270, 90]
    total = base - np.degrees(w * delay)
    if not base.size:
        return total
    floor = float(np.min(base)) - 360.0
    below = total < floor
    total[below] += 360.0 * np.ceil((floor - total[below]) / 360.0)
    return total
