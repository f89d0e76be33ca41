"""Result objects of the commands that are not studies: ``bench``, ``stats``, ``realize``, ``stability`` and
``identify``. Each wraps the plain-data report of its library function with the lines the CLI prints
(``summary_lines``), its tables and a writer; the CLI only parses, calls and prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fopidlab.configuration.document import Config
from fopidlab.errors import ConfigError
from fopidlab.io import atomic_write
from fopidlab.studies.base import Result
from fopidlab.text import fmt
from fopidlab.tuning.stats import DEFAULT_ALPHA, DEFAULT_DIGITS

if TYPE_CHECKING:  # the command bodies import these: loading a config imports every study module
    from fopidlab.sysid.arx import ArxFit

__all__ = [
    "BenchResult", "IdentifyResult", "RealizeResult", "StabilityResult", "StatsResult", "bench", "identify",
    "realize", "resolve_config", "stability", "stats",
]  # fmt: skip


def _poly_str(c: list[float]) -> str:
    n = len(c) - 1
    return " + ".join(f"{v:.4g} s^{n - i}" if n - i > 1 else (f"{v:.4g} s" if n - i == 1 else f"{v:.4g}")
                      for i, v in enumerate(c))  # fmt: skip


@dataclass(kw_only=True, repr=False, eq=False)
class BenchResult(Result):
    """Throughput of the batched kernel (:func:`benchmarks.kernel_bench.run_bench`)."""

    @property
    def tables(self) -> dict[str, Any]:
        import pandas as pd

        kinds = [k for k in self.summary if k not in ("settings", "machine")]
        return {"bench": pd.DataFrame([{"loop": k, **self.summary[k]} for k in kinds])}

    def summary_lines(self) -> list[str]:
        st = self.summary["settings"]
        lines = [
            f"dc_motor + backlash H=0.05, unit step, t_final {fmt(st['t_final'])} s, dt {fmt(st['dt'])} s, "
            f"{st['population']} random candidates in the paper's bounds, 1 thread"
        ]
        for kind in [k for k in self.summary if k not in ("settings", "machine")]:
            r = self.summary[kind]
            extra = ""
            if "ratio" in r:
                extra = (
                    f"; reference {r['ref_sims_per_s']:.1f} sims/s, ratio {r['ratio']:.2f}x; costs only (a "
                    f"tuning study's call) {r['costs_only_sims_per_s']:.1f} sims/s, "
                    f"{r['costs_only_ratio']:.2f}x"
                )
            if "ratio_to_shared" in r:
                extra = f"; {r['ratio_to_shared']:.2f}x the shared-plant pid case"
            lines.append(
                f"  {kind:7s}: {r['sims_per_s']:10.1f} simulations/s, {r['agent_steps_per_s']:.3e} "
                f"agent-steps/s ({r['steps']} steps; {r['seconds']:.3f} s for {r['population']}, "
                f"setup {r['setup_seconds']:.3f} s{extra})"
            )
        ref = self.summary["machine"].get("reference")
        lines.append(
            f"  reference kernels: {ref} (interleaved with the cases, best of the rounds)"
            if ref
            else "  reference kernels: not found (shared/bench/speed_ref.py or $FOPIDLAB_SPEED_REF)"
        )
        return lines


def bench(population: int = 1000, *, repeats: int = 1, seed: int = 0) -> BenchResult:
    """Time the kernel on the paper's PID and FOPID loops (``population`` random candidates each)."""
    # the bench lives outside the library (the top-level ``benchmarks`` package, installed beside fopidlab)
    from benchmarks.kernel_bench import KINDS, run_bench

    return BenchResult(summary=run_bench(population, repeats=repeats, seed=seed, kinds=KINDS))


@dataclass(kw_only=True, repr=False, eq=False)
class StatsResult(Result):
    """Friedman / Wilcoxon-Holm comparison of the optimisers of a tuning run (``summary`` holds the
    DataFrames ``summary`` and ``pairwise``, the run's tables, ``alpha`` and ``digits``)."""

    @property
    def tables(self) -> dict[str, Any]:
        return {"stats": self.summary["summary"], "stats_pairwise": self.summary["pairwise"]}

    def write(self, out_dir: str | Path) -> list[str]:
        self.out_dir = Path(out_dir)
        from fopidlab.tuning.stats import write_stats

        self.files = write_stats(self.summary, out_dir)
        return self.files

    def summary_lines(self) -> list[str]:
        res = self.summary

        def num(v: Any) -> str:
            return fmt(float(v), 5) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)

        lines: list[str] = []
        for stem, table in res["tables"].items():
            lines.append(f"{stem}:")
            shown = table.drop(columns=[c for c in ("run_id",) if c in table.columns])
            lines.append(shown.to_string(index=False, float_format=lambda v: fmt(float(v), 5)))
            lines.append("")
        lines.append(
            f"Friedman over the repeats; pairwise Wilcoxon, Holm; alpha = {res['alpha']}, "
            f"costs at {res['digits']} significant digits:"
        )
        for row in res["summary"].to_dict("records"):
            ranks = ", ".join(
                f"{k[len('mean_rank_') :]} {num(v)}" for k, v in row.items() if k.startswith("mean_rank_")
            )
            if row["best_significant"]:
                verdict = "significant"
            else:
                tied = row["not_significantly_worse"]
                verdict = "not significant"
                if tied:
                    verdict += f" (not significantly worse: {tied.replace(';', ', ')})"
            lines.append(
                f"  {row['bounds']} {row['cost']}: chi2 {num(row['friedman_chi2'])}, "
                f"p {num(row['friedman_p'])} (n = {row['n_repeats']}); mean ranks {ranks}; "
                f"best {row['best'] or 'n/a'}: {verdict}"
            )
        if self.files:
            lines.append(f"  wrote {', '.join(self.files)}")
        return lines


def stats(
    run_dir: str | Path, *, alpha: float = DEFAULT_ALPHA, digits: int | None = DEFAULT_DIGITS
) -> StatsResult:
    """The statistics of the tuning run in ``run_dir`` (nothing written; ``write(run_dir)`` is the CLI)."""
    from fopidlab.tuning.stats import optimizer_stats

    return StatsResult(summary=optimizer_stats(run_dir, alpha=alpha, digits=digits))


@dataclass(kw_only=True, repr=False, eq=False)
class RealizeResult(Result):
    """A controller's realization (Oustaloup tf/zpk/ss, or the discrete w coefficients) and its C code;
    written as ``realization.json`` and ``<name>_controller.c``."""

    c_code: str

    @property
    def tables(self) -> dict[str, Any]:
        """``w`` (the discrete law's coefficients) or, per Oustaloup element, its zeros and poles."""
        import pandas as pd

        data = self.summary
        if data["type"] == "discrete_fopid":
            return {"w": pd.DataFrame({"j": range(len(data["w"])), "w": data["w"]})}
        rows = [
            {"element": label, "kind": kind, "re": re, "im": im}
            for label, element in data["elements"].items()
            for kind in ("zeros", "poles")
            for re, im in element["zpk"][kind]
        ]
        return {"zpk": pd.DataFrame(rows, columns=["element", "kind", "re", "im"])}

    def write(self, out_dir: str | Path) -> list[str]:
        self.out_dir = Path(out_dir)
        from fopidlab.models.realize import write_realization

        self.files = write_realization(self.summary, self.c_code, out_dir)
        return self.files

    def summary_lines(self) -> list[str]:
        data = self.summary
        lines = [f"{data['name']}: {data['type']} controller"]
        if data["type"] == "discrete_fopid":
            p, g = data["parameters"], data["gains"]
            alpha = fmt(data["alpha"], 8)
            lines.append(f"  T = {fmt(p['T'])} s, M = {p['M']}, wc = {fmt(p['wc'])} rad/s, alpha = {alpha}")
            lines.append(
                f"  Kp = {fmt(g['Kp'], 8)}, Ki = {fmt(g['Ki'], 8)}, Kd = {fmt(g['Kd'], 8)}  (eq. 21)"
            )
            lines.append(
                "  " + ", ".join(f"w{j} = {fmt(w, 8)}" for j, w in enumerate(data["w"])) + "  (eq. 22)"
            )
        else:
            for label, element in data["elements"].items():
                lines.append(f"  {label} ~= ({_poly_str(element['tf']['num'])})")
                lines.append(f"      / ({_poly_str(element['tf']['den'])})")
            n = len(data["controller"]["A"])
            lines.append(f"  controller: {n} states (modal form); C code at ts = {fmt(data['ts'])} s")
        if self.files:
            lines.append(f"  wrote {', '.join(self.files)}")
        return lines


def resolve_config(target: str | Path, *, cost: str | None = None, box: str | None = None) -> Path:
    """The config file a command acts on: ``target`` itself, or for a tuning run's folder the
    ``best/<box>_<cost>.yaml`` that ``cost`` and ``box`` pick (absent or ambiguous: a ConfigError listing
    the choices, :func:`~fopidlab.studies.tuning_export.best_config_path`)."""
    from fopidlab.studies.tuning_export import best_config_path

    path = Path(target)
    if path.is_dir():
        return best_config_path(path, cost=cost, box=box)
    if cost is not None or box is not None:
        flags = " and ".join(f for f, v in (("--cost", cost), ("--box", box)) if v is not None)
        raise ConfigError(f"{flags}: only with the folder of a tuning run, not with the config file {path}")
    return path


def realize(config: Config, *, ts: float | None = None, precision: str = "float") -> RealizeResult:
    """Realize ``config``'s controller (``ts``: the C code's sampling period, default ``simulation.dt``;
    ``precision``: the C code's real type, float or double)."""
    from fopidlab.models.realize import c_source, saturation_limits
    from fopidlab.models.realize import realize as realize_report

    data = realize_report(config, None, ts=ts, precision=precision)
    if hasattr(config.loop.plant, "realization_summary"):  # a fractional plant: the realization it steps
        data["plant"] = config.loop.plant.realization_summary()
    return RealizeResult(
        summary=data,
        c_code=c_source(
            config.loop.controller, config.name, data.get("ts", ts), saturation_limits(config.loop), precision
        ),
    )


@dataclass(kw_only=True, repr=False, eq=False)
class StabilityResult(Result):
    """Matignon's test and the gain crossover of a config's loop (and the sampled loop's spectral radius)."""

    name: str

    @property
    def tables(self) -> dict[str, Any]:
        """``roots``: the roots of Q(sigma) with |arg sigma| against q pi/2 (when Matignon's test ran)."""
        import pandas as pd

        m = self.summary["matignon"]
        if not m["checked"]:
            return {}
        roots = np.array(m["roots"], dtype=float).reshape(-1, 2)
        args = np.abs(np.arctan2(roots[:, 1], roots[:, 0]))
        frame = pd.DataFrame({"re": roots[:, 0], "im": roots[:, 1], "abs_arg": args})
        frame["unstable_sector"] = frame["abs_arg"] <= m["threshold"]
        return {"roots": frame}

    def write(self, out_dir: str | Path) -> list[str]:
        self.out_dir = Path(out_dir)
        atomic_write(self.out_dir / "stability.json", json.dumps(self.summary, indent=2) + "\n")
        self.files = [str(self.out_dir / "stability.json")]
        return self.files

    def summary_lines(self) -> list[str]:
        from fopidlab.analysis.nyquist import verdict_text

        rep = self.summary
        c = rep["controller"]
        gains = ", ".join(f"{k} {fmt(c[k])}" for k in ("kp", "ki", "kd", "lam", "mu"))
        lines = [f"{self.name}: {gains}" + ("" if c["N_F"] is None else f", N_F {fmt(c['N_F'])}")]
        m = rep["matignon"]
        if m["checked"]:
            o = m["orders_used"]
            verdict = (
                "stable" if m["stable"] else f"UNSTABLE ({m['n_unstable']} roots in the unstable sector)"
            )
            orders = f"lam {fmt(o['lam'])}, mu {fmt(o['mu'])}"
            lines.append(
                f"  Matignon, q = {fmt(m['q'])} (orders used: {orders}), deg Q(sigma) = {m['degree']}"
            )
            terms = " + ".join(f"{c:.6g} sigma^{k}" for k, c in m["polynomial"]).replace("+ -", "- ")
            lines.append(f"  Q(sigma) = {terms}")
            lines.append(
                f"  min |arg sigma| = {m['min_abs_arg']:.6g} vs q pi/2 = {m['threshold']:.6g}: {verdict}"
            )
        else:
            lines.append(f"  Matignon: not checked ({m['reason']})")
        for name, v in rep.get("nyquist", {}).items():
            lines.append(f"  Nyquist [{name}]: {verdict_text(v)}")
        if rep["wc"] is not None:
            pm = fmt(rep["phase_margin_deg"], 4)
            lines.append(f"  gain crossover wc = {rep['wc']:.6g} rad/s, phase margin {pm} deg")
        s = rep.get("sampled_loop")
        if s is not None:
            if s["checked"]:
                state = "stable" if s["stable"] else ("marginal" if s["marginal"] else "UNSTABLE")
                rho = s["spectral_radius"]
                lines.append(f"  sampled loop (T = {fmt(s['T'])} s): spectral radius {rho:.6g}: {state}")
            else:
                lines.append(f"  sampled loop: not checked ({s['reason']})")
        return lines


def stability(config: Config, *, q: float = 0.01) -> StabilityResult:
    """Matignon's test (commensurate order ``q``) of ``config``'s plant and continuous FOPID, and the
    Nyquist verdict of the loop (every plant, dead time included; the sampled loop in z)."""
    from fopidlab.analysis.nyquist import loop_verdicts
    from fopidlab.analysis.stability import stability_report

    report = stability_report(config.loop.plant, config.loop.controller, q=q)
    verdicts = loop_verdicts(config.loop.plant, config.loop.controller)
    report["nyquist"] = {name: v.as_dict() for name, v in verdicts.items()}
    return StabilityResult(summary=report, name=config.name)


@dataclass(kw_only=True, repr=False, eq=False)
class IdentifyResult(Result):
    """An identified ARX model: coefficients, fits, residual checks (``summary``), the model and the record
    (``fit``); written as model.yaml (a config ``plant`` section), identification.json and comparison.csv."""

    fit: ArxFit

    @property
    def tables(self) -> dict[str, Any]:
        import pandas as pd

        f = self.fit
        t = np.arange(f.y.size) * self.summary["ts"]
        return {
            "comparison": pd.DataFrame({"t": t, "u": f.u, "y": f.y, "y_pred": f.y_pred, "y_sim": f.y_sim})
        }

    def write(self, out_dir: str | Path) -> list[str]:
        self.out_dir = Path(out_dir)
        self.files = self.fit.write(out_dir)
        return self.files

    def summary_lines(self) -> list[str]:
        rep, o = self.summary, self.summary["orders"]
        method = rep["method"]
        fg = f", forgetting {fmt(rep['forgetting'])}" if method == "rls" else ""
        lines = [f"{rep['data']}: {rep['samples']} samples at ts = {fmt(rep['ts'])} s; ARX na={o['na']} "
                 f"nb={o['nb']} delay={o['delay']} by {method}{fg}"]  # fmt: skip
        lines.append("  a = [" + ", ".join(f"{v:.6g}" for v in rep["a"]) + "]")
        lines.append("  b = [" + ", ".join(f"{v:.6g}" for v in rep["b"]) + "]")
        for kind in ("prediction", "simulation"):
            f = rep[kind]
            lines.append(f"  {kind}: fit {f['fit_percent']:.2f} % (NRMSE), RMSE {f['rmse']:.4g}")
        r = rep["residuals"]
        white = "white" if r["white"] else "NOT white"
        indep = "independent" if r["independent"] else "NOT independent"
        lines.append(f"  residuals: autocorrelation max {r['autocorr_max']:.3g} ({r['autocorr_outside']} of "
                     f"{r['max_lag']} lags outside +-{r['band_99']:.3g}: {white}); cross-correlation with u "
                     f"max {r['crosscorr_max']:.3g} ({indep})")  # fmt: skip
        lines.append(f"  {'stable' if rep['stable'] else 'UNSTABLE'} model, DC gain {fmt(rep['dc_gain'])}")
        if self.files:
            lines.append(f"  wrote {', '.join(self.files)}")
        return lines


def identify(
    data: str | Path, *, na: int = 2, nb: int = 3, delay: int = 0, forgetting: float = 1.0,
    method: str = "rls", ts: float | None = None,
) -> IdentifyResult:  # fmt: skip
    """Identify an ARX model from the CSV ``data`` (columns u, y and t, or give ``ts``)."""
    from fopidlab.sysid.arx import fit_arx

    fit = fit_arx(data, na=na, nb=nb, delay=delay, forgetting=forgetting, method=method, ts=ts)
    return IdentifyResult(summary=fit.report, fit=fit)
