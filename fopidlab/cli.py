"""The ``fopidlab`` command line: a thin layer over the (silent) library.

Each command parses its arguments, calls one library function that returns plain data, and prints it. User
errors (:class:`~fopidlab.errors.ConfigError`: a bad config, a missing file, a YAML syntax error, a bad
option value, or an output folder that cannot be written) are handled in one place, :func:`_user_errors`,
which every command gets through :class:`_App`: ``fopidlab: error: <message>`` on stderr, one line, exit
code 2, no traceback. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from fopidlab import __version__
from fopidlab.errors import ConfigError

EXIT_USER_ERROR = 2


def _fail(message: str) -> typer.Exit:
    typer.echo(f"fopidlab: error: {' '.join(str(message).split())}", err=True)
    return typer.Exit(EXIT_USER_ERROR)


def _user_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn user errors into one line on stderr and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ConfigError as exc:
            raise _fail(str(exc)) from None
        except OSError as exc:  # e.g. an --out folder that cannot be created or written
            what = exc.strerror or str(exc)
            raise _fail(f"{exc.filename}: {what}" if exc.filename else what) from None

    return wrapper


class _App(typer.Typer):
    """Typer app whose every command is wrapped by :func:`_user_errors`."""

    def command(self, *args: Any, **kwargs: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        register = super().command(*args, **kwargs)

        def decorator(func: Callable[..., Any]) -> Callable[..., Any]:
            register(_user_errors(func))
            return func

        return decorator


app = _App(
    name="fopidlab",
    help="Fractional-order PID control lab: simulate nonlinear loops with delay, tune, reproduce papers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"fopidlab {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """Fractional-order PID control lab (Dakua & Pati 2024; Sousa & Barreto)."""


# --------------------------------------------------------------------------------------------------------
# printing
# --------------------------------------------------------------------------------------------------------


def _g(value: Any, digits: int = 5) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _loop_line(loop: dict[str, Any]) -> str:
    def params(d: dict[str, Any], keys: tuple[str, ...]) -> str:
        return ", ".join(f"{k}={_g(d[k])}" for k in keys if k in d)

    plant = loop["plant"]["type"]
    nls = " + ".join(
        f"{nl['type']}({', '.join(f'{k}={_g(v)}' for k, v in nl.items() if k != 'type')})"
        for nl in loop["nonlinearity"]
    )
    c = loop["controller"]
    ctrl = c["type"]
    if ctrl != "none":
        ctrl += (
            f"({params(c, ('kp', 'ki', 'kd', 'lam', 'mu', 'N_F'))}; derivative on {c.get('derivative_on')})"
        )
    return " -> ".join(p for p in (ctrl, nls, plant) if p)


def format_simulate_summary(s: dict[str, Any]) -> list[str]:
    """Human-readable lines for a ``simulate`` summary."""
    st = s["settings"]
    lines = [f"{s['name']}: {_loop_line(s['loop'])}"]
    ref = f"unit step x {_g(st['amplitude'])}" if st["reference"] == "step" else "zero reference"
    lines.append(
        f"  {ref}, initial output {_g(st['initial_output'])}, "
        f"t_final {_g(st['t_final'])} s, dt {_g(st['dt'])} s"
    )
    if s["status"] != "ok":
        lines.append("  DIVERGED: the output left the divergence limit (unstable loop)")
    lines.append(f"  final value {_g(s['y_final'])}, peak {_g(s['y_peak'])} at t = {_g(s['t_peak'])} s")
    lines.append(f"  ISE {_g(s['ise'])}, IAE {_g(s['iae'])}, ITSE {_g(s['itse'])}, ITAE {_g(s['itae'])}")
    if "step" in s:
        p = s["step"]
        lines.append(
            f"  rise time {_g(p['rise_time'])} s, settling time {_g(p['settling_time'])} s (2 %), "
            f"overshoot {_g(p['overshoot_pct'])} %, steady-state error {_g(p['steady_state_error'])}"
        )
    if "oscillation" in s:
        o = s["oscillation"]
        if o["frequency"] is not None:
            w0, w1 = o["window"]
            lines.append(
                f"  steady oscillation of e over [{_g(w0)}, {_g(w1)}] s ({o['n_periods']} periods): "
                f"amplitude (fundamental) {_g(o['amplitude'])}, half peak-to-peak {_g(o['half_p2p'])}, "
                f"frequency {_g(o['frequency'])} rad/s (period {_g(o['period'])} s)"
            )
        lines.append("  settled" if o["settled"] else f"  {o['message']}")
    lines.append(
        f"  wrote {', '.join(s['files'])}"
        + (f" (csv: every {s['csv_stride']} samples)" if s.get("csv_stride", 1) > 1 else "")
    )
    return lines


def _generic_lines(summary: dict[str, Any], indent: str = "") -> list[str]:
    lines = []
    for key, value in summary.items():
        if isinstance(value, dict):
            lines.append(f"{indent}{key}:")
            lines.extend(_generic_lines(value, indent + "  "))
        else:
            lines.append(f"{indent}{key}: {_g(value) if isinstance(value, float) else value}")
    return lines


def _print_summary(summary: dict[str, Any]) -> None:
    lines = (
        format_simulate_summary(summary) if summary.get("study") == "simulate" else _generic_lines(summary)
    )
    for line in lines:
        typer.echo(line)


# --------------------------------------------------------------------------------------------------------
# commands
# --------------------------------------------------------------------------------------------------------

ConfigArg = Annotated[Path, typer.Argument(help="YAML config file (see README.md, 'Config schema').")]
OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="Output folder (default: runs/<config name>/)."),
]


def _out_dir(out: Path | None, config: Any) -> Path:
    return out if out is not None else Path("runs") / config.name


@app.command()
def simulate(
    config: ConfigArg,
    out: OutOpt = None,
    every: Annotated[
        int | None,
        typer.Option(
            "--every", help="Write every N-th sample to response.csv (default: at most 100001 rows)."
        ),
    ] = None,
) -> None:
    """Simulate the config's loop once: response.csv (t, r, e, u, v, y), response.png and a summary."""
    from fopidlab.config import load_config
    from fopidlab.studies.simulate import simulate_study

    cfg = load_config(config)
    _print_summary(simulate_study(cfg, _out_dir(out, cfg), csv_every=every))


@app.command()
def run(
    config: ConfigArg,
    out: OutOpt = None,
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", help="Parallel worker processes (studies that use them).")
    ] = 2,
    quick: Annotated[bool, typer.Option("--quick", help="A reduced, fast version of the study.")] = False,
    backend: Annotated[
        str | None,
        typer.Option(
            "--backend",
            help="local (--jobs processes here) or dask (the workers of --scheduler; default: "
            "the config's runner section, else local).",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Address of a running dask scheduler, tcp://HOST:PORT."),
    ] = None,
) -> None:
    """Run the study the config names (its "study:" key, default simulate) and print its summary."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from fopidlab.config import load_config
    from fopidlab.studies import run_study
    from fopidlab.studies.backends import with_runner

    cfg = with_runner(load_config(config), backend, scheduler)
    # The progress bar goes to stderr and only to a terminal: piped or captured output stays clean.
    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=_stderr_console(), transient=True, disable=not sys.stderr.isatty(),
    ) as bar:  # fmt: skip
        task = bar.add_task(f"{cfg.name}", total=None)

        def progress(done: int, total: int, label: str) -> None:
            bar.update(task, completed=done, total=total, description=f"{cfg.name} {label}".strip())

        summary = run_study(cfg, _out_dir(out, cfg), jobs=jobs, quick=quick, progress=progress)
    _print_summary(summary)


def _stderr_console():
    from rich.console import Console

    return Console(stderr=True)


@app.command()
def bench(
    as_json: Annotated[bool, typer.Option("--json", help="Print the result as one JSON object.")] = False,
    population: Annotated[
        int, typer.Option("--population", "-P", min=1, help="Candidates per loop (paper: 1000).")
    ] = 1000,
    repeats: Annotated[int, typer.Option("--repeats", min=1, help="Timed repetitions (best is kept).")] = 1,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the random candidates.")] = 0,
) -> None:
    """Time the batched kernel on the paper's PID and FOPID loops (single thread, compile call excluded)."""
    from fopidlab.sim.bench import KINDS, run_bench

    result = run_bench(population, repeats=repeats, seed=seed, kinds=KINDS)
    if as_json:
        typer.echo(json.dumps(result))
        return
    st = result["settings"]
    typer.echo(
        f"dc_motor + backlash H=0.05, unit step, t_final {_g(st['t_final'])} s, dt {_g(st['dt'])} s, "
        f"{st['population']} random candidates in the paper's bounds, 1 thread"
    )
    for kind in [k for k in result if k not in ("settings", "machine")]:
        r = result[kind]
        typer.echo(
            f"  {kind:7s}: {r['sims_per_s']:10.1f} simulations/s, {r['agent_steps_per_s']:.3e} agent-steps/s "
            f"({r['steps']} steps; {r['seconds']:.3f} s for {r['population']}, "
            f"setup {r['setup_seconds']:.3f} s)"
        )


@app.command()
def stats(
    run_dir: Annotated[Path, typer.Argument(help="Folder of a tuning run (with results.csv).")],
    alpha: Annotated[float, typer.Option("--alpha", help="Significance level of the tests.")] = 0.05,
    digits: Annotated[
        int, typer.Option("--digits", help="Compare costs at this many significant digits (ties below).")
    ] = 6,
) -> None:
    """Print a tuning run's tables; per cost Friedman's test, mean ranks, pairwise Wilcoxon (Holm) and the
    best optimiser with its significance; writes stats.csv and stats_pairwise.csv into RUN_DIR."""
    from fopidlab.tuning.stats import run_stats

    res = run_stats(run_dir, alpha=alpha, digits=digits)

    def fmt(v: Any) -> str:
        return _g(float(v), 5) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)

    for stem, table in res["tables"].items():
        typer.echo(f"{stem}:")
        shown = table.drop(columns=[c for c in ("run_id",) if c in table.columns])
        typer.echo(shown.to_string(index=False, float_format=lambda v: _g(float(v), 5)))
        typer.echo("")
    typer.echo(
        f"Friedman over the repeats; pairwise Wilcoxon, Holm; alpha = {res['alpha']}, "
        f"costs at {res['digits']} significant digits:"
    )
    for row in res["summary"].to_dict("records"):
        ranks = ", ".join(
            f"{k[len('mean_rank_') :]} {fmt(v)}" for k, v in row.items() if k.startswith("mean_rank_")
        )
        if row["best_significant"]:
            verdict = "significant"
        else:
            tied = row["not_significantly_worse"]
            verdict = "not significant"
            if tied:
                verdict += f" (not significantly worse: {tied.replace(';', ', ')})"
        typer.echo(
            f"  {row['bounds']} {row['cost']}: chi2 {fmt(row['friedman_chi2'])}, p {fmt(row['friedman_p'])} "
            f"(n = {row['n_repeats']}); mean ranks {ranks}; best {row['best'] or 'n/a'}: {verdict}"
        )
    typer.echo(f"  wrote {', '.join(res['files'])}")


@app.command()
def diagnose(
    model: Annotated[
        Path,
        typer.Option(
            "--model", "-m", help="Nominal model YAML: plant, optional nonlinearity and controller."
        ),
    ],
    data: Annotated[
        Path | None,
        typer.Option("--data", "-d", help="Measured CSV: t and u, y (open loop) or r, y (closed loop)."),
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", "-o", help="Output folder (default: runs/diagnose_<model>/).")
    ] = None,
    quick: Annotated[bool, typer.Option("--quick", help="Coarser grids and a smaller re-tuning.")] = False,
) -> None:
    """What the model gets wrong on measured data, the cause (a fitted model extension) and the gain."""
    from fopidlab.diagnosis import format_summary, load_model, resolve_data_path, run_diagnosis

    loop, settings, name = load_model(model)
    if data is None:
        if settings.data is None:
            raise ConfigError("--data: required (or diagnose.data in the model file)")
        data = resolve_data_path(settings.data, model.parent)
    out_dir = out if out is not None else Path("runs") / f"diagnose_{name}"
    for line in format_summary(run_diagnosis(loop, settings, data, out_dir, name, quick=quick)):
        typer.echo(line)


# --------------------------------------------------------------------------------------------------------
# embedded FOPID: realization, stability, identification (Sousa & Barreto)
# --------------------------------------------------------------------------------------------------------


def _poly_str(c: list[float]) -> str:
    n = len(c) - 1
    return " + ".join(f"{v:.4g} s^{n - i}" if n - i > 1 else (f"{v:.4g} s" if n - i == 1 else f"{v:.4g}")
                      for i, v in enumerate(c))  # fmt: skip


JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as one JSON object.")]


@app.command()
def realize(
    config: ConfigArg,
    out: OutOpt = None,
    as_json: JsonOpt = False,
    ts: Annotated[
        float | None,
        typer.Option("--ts", help="Sampling period of a continuous controller's C code (default: dt)."),
    ] = None,
) -> None:
    """Realize the config's controller: realization.json (Oustaloup tf/zpk/ss or the discrete w coefficients)
    and a self-contained C file (state struct + step function) for a microcontroller."""
    from fopidlab.config import load_config
    from fopidlab.models.realize import realize as realize_controller

    cfg = load_config(config)
    data = realize_controller(cfg, _out_dir(out, cfg), ts=ts)
    if as_json:
        typer.echo(json.dumps(data))
        return
    typer.echo(f"{data['name']}: {data['type']} controller")
    if data["type"] == "discrete_fopid":
        p, g = data["parameters"], data["gains"]
        alpha = _g(data["alpha"], 8)
        typer.echo(f"  T = {_g(p['T'])} s, M = {p['M']}, wc = {_g(p['wc'])} rad/s, alpha = {alpha}")
        typer.echo(f"  Kp = {_g(g['Kp'], 8)}, Ki = {_g(g['Ki'], 8)}, Kd = {_g(g['Kd'], 8)}  (eq. 21)")
        typer.echo("  " + ", ".join(f"w{j} = {_g(w, 8)}" for j, w in enumerate(data["w"])) + "  (eq. 22)")
    else:
        for label, element in data["elements"].items():
            typer.echo(f"  {label} ~= ({_poly_str(element['tf']['num'])})")
            typer.echo(f"      / ({_poly_str(element['tf']['den'])})")
        n = len(data["controller"]["A"])
        typer.echo(f"  controller: {n} states (modal form); C code at ts = {_g(data['ts'])} s")
    typer.echo(f"  wrote {', '.join(data['files'])}")


@app.command()
def stability(
    config: ConfigArg,
    as_json: JsonOpt = False,
    q: Annotated[float, typer.Option("--q", help="Commensurate order q = 1/n (sigma = s^q).")] = 0.01,
) -> None:
    """Matignon's stability test of the config's loop (plant + continuous FOPID) and its gain crossover."""
    from fopidlab.analysis.stability import stability_report
    from fopidlab.config import load_config

    cfg = load_config(config)
    rep = stability_report(cfg.loop.plant, cfg.loop.controller, q=q)
    if as_json:
        typer.echo(json.dumps(rep))
        return
    c = rep["controller"]
    gains = ", ".join(f"{k} {_g(c[k])}" for k in ("kp", "ki", "kd", "lam", "mu"))
    typer.echo(f"{cfg.name}: {gains}" + ("" if c["N_F"] is None else f", N_F {_g(c['N_F'])}"))
    m = rep["matignon"]
    if m["checked"]:
        o = m["orders_used"]
        verdict = "stable" if m["stable"] else f"UNSTABLE ({m['n_unstable']} roots in the unstable sector)"
        typer.echo(f"  Matignon, q = {_g(m['q'])} (orders used: lam {_g(o['lam'])}, mu {_g(o['mu'])}), "
                   f"deg Q(sigma) = {m['degree']}")  # fmt: skip
        terms = " + ".join(f"{c:.6g} sigma^{k}" for k, c in m["polynomial"]).replace("+ -", "- ")
        typer.echo(f"  Q(sigma) = {terms}")
        typer.echo(f"  min |arg sigma| = {m['min_abs_arg']:.6g} vs q pi/2 = {m['threshold']:.6g}: {verdict}")
    else:
        typer.echo(f"  Matignon: not checked ({m['reason']})")
    if rep["wc"] is not None:
        pm = _g(rep["phase_margin_deg"], 4)
        typer.echo(f"  gain crossover wc = {rep['wc']:.6g} rad/s, phase margin {pm} deg")
    s = rep.get("sampled_loop")
    if s is not None:
        if s["checked"]:
            state = "stable" if s["stable"] else ("marginal" if s["marginal"] else "UNSTABLE")
            rho = s["spectral_radius"]
            typer.echo(f"  sampled loop (T = {_g(s['T'])} s): spectral radius {rho:.6g}: {state}")
        else:
            typer.echo(f"  sampled loop: not checked ({s['reason']})")


def format_analysis(d: dict[str, Any]) -> list[str]:
    """Human-readable lines for an ``analyze`` result (``AnalysisResult.data``)."""
    lines = [f"{d['name']}: {d['loop_line']}"]
    for s in d["margins"]:
        lines.append(
            f"  margins [{s['variant']}] on [{_g(s['w_min_rad_s'])}, {_g(s['w_max_rad_s'])}] rad/s: "
            f"GM {_g(s['gain_margin'])} ({_g(s['gain_margin_db'], 4)} dB) at "
            f"{_g(s['phase_crossover_rad_s'])} rad/s, PM {_g(s['phase_margin_deg'], 4)} deg at "
            f"{_g(s['gain_crossover_rad_s'])} rad/s, "
            f"delay margin {_g(s['delay_margin_s'])} s"
        )
        lines.append(
            f"    Ms {_g(s['Ms'], 4)}, Mt {_g(s['Mt'], 4)}, bandwidth {_g(s['bandwidth_rad_s'])} rad/s; "
            f"{s['n_gain_crossings']} gain and {s['n_phase_crossings']} phase crossing(s) (margins.csv)"
        )
    df = d["describing_function"]
    if df["method"] == "none":
        lines.append("  describing function: the loop has no nonlinearity")
    else:
        lines.append(
            f"  describing function ({df['method']}), X in [{_g(df['X_range'][0])}, {_g(df['X_range'][1])}]:"
        )
        for variant, cycles in d["limit_cycles"].items():
            if not cycles:
                lines.append(f"    [{variant}] none: the Nyquist curve misses the -1/N(X) locus in the box")
            for c in cycles:
                st = "stable" if c["stable"] else "unstable"
                lines.append(
                    f"    [{variant}] X = {_g(c['amplitude'])}, w = {_g(c['frequency_rad_s'])} rad/s ({st})"
                )
    sim = d.get("simulation")
    if sim:
        head = f"  simulated from y(0) = {_g(sim['initial_output'])}, {_g(sim['t_final'])} s: "
        if sim["oscillating"]:
            lines.append(
                head + f"X = {_g(sim['amplitude'])}, w = {_g(sim['frequency_rad_s'])} rad/s (settled)"
            )
        else:
            lines.append(head + (sim["message"] or "no oscillation"))
        for r in d["comparison"]:
            if not sim["oscillating"]:
                lines.append(
                    f"    [{r['variant']}] the predicted stable cycle is not reached from this start"
                )
                continue
            lines.append(
                f"    [{r['variant']}] prediction vs simulation: "
                f"amplitude {_g(r['amplitude_diff_pct'], 3)} %, "
                f"frequency {_g(r['frequency_diff_pct'], 3)} %"
            )
    for note in d["notes"]:
        lines.append(f"  note: {note}")
    return lines


@app.command()
def analyze(
    config: ConfigArg,
    out: OutOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Margins of the linear loop (every crossing), describing-function limit cycles, the simulated cycle
    beside them, Bode / Nyquist / step figures: analysis.json, CSV tables and PNGs in DIR."""
    import fopidlab.studies  # noqa: F401 (registers every study, so any config loads)
    from fopidlab.analysis.analyze import analyze_loop
    from fopidlab.config import load_config

    cfg = load_config(config)
    result = analyze_loop(cfg)
    files = result.write(_out_dir(out, cfg))
    if as_json:
        typer.echo(result.to_json().rstrip())
        return
    for line in format_analysis(result.data):
        typer.echo(line)
    typer.echo(f"  wrote {', '.join(str(p) for p in files)}")


@app.command()
def identify(
    data: Annotated[Path, typer.Option("--data", help="CSV with columns u, y (and t, or give --ts).")],
    na: Annotated[int, typer.Option("--na", help="Order of A(z^-1).")] = 2,
    nb: Annotated[int, typer.Option("--nb", help="Number of b coefficients (b0 ... b_{nb-1}).")] = 3,
    delay: Annotated[int, typer.Option("--delay", help="Input delay in samples.")] = 0,
    forgetting: Annotated[float, typer.Option("--forgetting", help="RLS forgetting (S&B: 0.96).")] = 1.0,
    method: Annotated[str, typer.Option("--method", help="rls (recursive, eqs. 7-9) or ls (batch).")] = "rls",
    ts: Annotated[float | None, typer.Option("--ts", help="Sampling period when the data has no t.")] = None,
    out: OutOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Identify an ARX model (S&B sec. II); writes model.yaml (a config 'plant' section), identification.json
    and comparison.csv (default folder runs/identify_<data stem>/)."""
    from fopidlab.sysid.arx import identify as identify_arx

    out_dir = out if out is not None else Path("runs") / f"identify_{Path(data).stem}"
    rep = identify_arx(data, na=na, nb=nb, delay=delay, forgetting=forgetting, method=method, ts=ts,
                       out_dir=out_dir)  # fmt: skip
    if as_json:
        typer.echo(json.dumps(rep))
        return
    fg = f", forgetting {_g(forgetting)}" if method == "rls" else ""
    typer.echo(f"{rep['data']}: {rep['samples']} samples at ts = {_g(rep['ts'])} s; ARX na={na} nb={nb} "
               f"delay={delay} by {method}{fg}")  # fmt: skip
    typer.echo("  a = [" + ", ".join(f"{v:.6g}" for v in rep["a"]) + "]")
    typer.echo("  b = [" + ", ".join(f"{v:.6g}" for v in rep["b"]) + "]")
    for kind in ("prediction", "simulation"):
        f = rep[kind]
        typer.echo(f"  {kind}: fit {f['fit_percent']:.2f} % (NRMSE), RMSE {f['rmse']:.4g}")
    r = rep["residuals"]
    white = "white" if r["white"] else "NOT white"
    indep = "independent" if r["independent"] else "NOT independent"
    typer.echo(f"  residuals: autocorrelation max {r['autocorr_max']:.3g} ({r['autocorr_outside']} of "
               f"{r['max_lag']} lags outside +-{r['band_99']:.3g}: {white}); cross-correlation with u max "
               f"{r['crosscorr_max']:.3g} ({indep})")  # fmt: skip
    typer.echo(f"  {'stable' if rep['stable'] else 'UNSTABLE'} model, DC gain {_g(rep['dc_gain'])}")
    typer.echo(f"  wrote {', '.join(rep['files'])}")


def main() -> None:  # pragma: no cover - ``python -m fopidlab.cli``
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
