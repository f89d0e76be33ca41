"""``fopidlab.io.save_figure`` lays a constrained-layout PNG out once instead of twice (issue 19 item 5: a
figure's layout pass was ~40 % of its cost, and the studies, analyze and diagnose write dozens): the file
must be the bytes matplotlib's own ``savefig`` writes for the same figure (the reference: a pickled copy of
the unsaved figure saved by ``savefig``), and the figure keeps its layout engine."""

import io
import pickle

import numpy as np

from fopidlab.io import save_figure


def _figures():
    """The library's own figure (``plot()`` of a simulation) and a pyplot figure with what moves a
    constrained layout: a legend at 'best', a twin axis, a suptitle, a two-line label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import fopidlab as fl
    from fopidlab.models.controllers import PID
    from fopidlab.models.nonlinearities import Backlash
    from fopidlab.models.plants import DcMotorPlant
    from fopidlab.sim.engine import Loop

    loop = Loop(DcMotorPlant(delay=0.01), PID(kp=10.0, kd=1.0), [Backlash(H=0.05)])
    yield fl.simulate(loop, t_final=0.5).plot()
    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 7), constrained_layout=True)
    t = np.linspace(0.0, 10.0, 4000)
    a1.plot(t, np.sin(t), label="sin")
    a1.plot(t, 1e4 * np.cos(3 * t), label="10^4 cos 3t")
    a1.legend(loc="best")
    a1.twinx().semilogy(t, np.exp(t), color="k")
    a2.plot(t, np.tanh(t - 5), label="tanh")
    a2.set_xlabel("time, s")
    a2.set_ylabel("a long label\non two lines")
    fig.suptitle("constrained layout")
    yield fig
    plt.close(fig)


def test_save_figure_writes_matplotlibs_bytes(tmp_path):
    kwargs = {"dpi": 110}  # the studies' dpi; the figure's own is 100
    for i, fig in enumerate(_figures()):
        assert fig.get_layout_engine() is not None
        engine = type(fig.get_layout_engine())
        copy = pickle.loads(pickle.dumps(fig))
        ref = io.BytesIO()
        copy.savefig(ref, format="png", **kwargs)
        save_figure(fig, tmp_path / f"f{i}.png", **kwargs)
        assert (tmp_path / f"f{i}.png").read_bytes() == ref.getvalue(), i
        assert isinstance(fig.get_layout_engine(), engine)  # restored
