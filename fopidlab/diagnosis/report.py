"""A diagnosis' outputs: diagnosis.json, report.md, extended_model.yaml, the figures, the printed summary.

Everything here reads a finished :class:`fopidlab.diagnosis.selection.Diagnosis` (or its summary dict) and
computes nothing new, so what is written and what is printed cannot disagree.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fopidlab.diagnosis.data import reference_step
from fopidlab.diagnosis.export import jsonable, loop_to_dict
from fopidlab.diagnosis.extensions import EXTENSIONS, default_catalogue
from fopidlab.diagnosis.selection import Diagnosis
from fopidlab.io import atomic_write, save_figure
from fopidlab.text import fmt as text_fmt


def extended_model_document(diag: Diagnosis, name: str) -> dict[str, Any]:
    """``extended_model.yaml``'s content: the extended loop and a simulation section matching the record."""
    d = diag.data
    doc: dict[str, Any] = {"name": f"{name}_extended"}
    effects = ", ".join(f"{k} = {v:.6g}" for k, v in diag.parameters.items()) or "none"
    desc = f"nominal model of {name} extended by fopidlab diagnose ({effects})"
    if diag.offset:
        desc += f"; the measured output carries an offset of {diag.offset:.6g} (not part of the loop)"
    if math.isfinite(diag.parameters.get("sensor_clip", math.inf)):
        desc += (
            f"; the sensor clips the measured output at {diag.parameters['sensor_clip'] + d.y_offset:.6g} "
            "(not part of the loop)"
        )
    # no loop element of their own
    for key in ("sensor_quant", "output_map", "input_map", "friction", "stribeck", "stribeck_velocity"):
        if diag.parameters.get(key):
            desc += f"; {EXTENSIONS[key].label} = {diag.parameters[key]:.6g} (not part of the loop)"
    if diag.parameters.get("sensor_lag"):
        desc += f"; the sensor lag {diag.parameters['sensor_lag']:.6g} s is in the plant (the same record)"
    doc["description"] = desc
    doc["study"] = "simulate"
    doc.update(loop_to_dict(diag.extended))
    if d.kind == "closed":
        st = reference_step(d)
        dt = d.dt / diag.settings.substeps
        doc["simulation"] = {
            "t_final": float(d.t[-1] - d.t[st.index]),
            "dt": dt,
            "reference": "step",
            "amplitude": st.amplitude,
        }
    else:
        doc["simulation"] = {"t_final": float(d.t[-1]), "dt": d.dt / diag.settings.substeps}
    return doc


def diagnosis_summary(diag: Diagnosis, name: str) -> dict[str, Any]:
    d = diag.data
    return {
        "study": "diagnose",
        "name": name,
        "verdict": diag.verdict,
        "cause": diag.cause,
        "partial": diag.partial or None,
        "pointers": diag.pointers,
        "refit": diag.refit,
        "explanation": diag.explanation,
        "intervals": diag.intervals,
        "identifiability": diag.identifiability,
        "static_map": diag.static_map,
        "parameters": diag.parameters,
        "fit_before": diag.fit_before,
        "fit_after": diag.fit_after,
        "gain": diag.gain,
        "output_offset": diag.offset,
        "candidates": [c.to_dict() for c in diag.candidates],
        "residual_tests": {"nominal": diag.residual_nominal, "extended": diag.residual_extended},
        "metrics": diag.metrics,
        "selection": diag.steps,
        "retune": diag.retune,
        "data": {
            "source": d.source,
            "kind": d.kind,
            "samples": d.n,
            "dt": d.dt,
            "duration": float(d.t[-1]),
            "y_offset": d.y_offset,
            "u_offset": d.u_offset,
            "time_jitter": d.jitter,
            "resampled": d.resampled,
            "outliers_replaced": d.outliers,
            "heldout_samples": int(diag.hold_mask.sum()),
        },
        "settings": {
            "hold": diag.settings.hold,
            "split": diag.settings.split,
            "blocks": diag.settings.blocks,
            "alpha": diag.settings.alpha,
            "min_improvement": diag.settings.min_improvement,
            "max_effects": diag.settings.max_effects,
            "substeps": diag.settings.substeps,
            "extensions": list(diag.settings.extensions or default_catalogue()),
        },
        "nominal_model": loop_to_dict(diag.nominal),
        "extended_model": loop_to_dict(diag.extended),
    }


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _shade(ax: Any, t: np.ndarray, mask: np.ndarray) -> None:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        ax.axvspan(t[a], t[min(b, t.size - 1)], color="0.92", lw=0)


def plot_compare(diag: Diagnosis, path: Path, title: str) -> None:
    plt = pyplot()
    d = diag.data
    fig, (ax1, ax2) = plt.subplots(
        2, 1, sharex=True, figsize=(9, 6.5), constrained_layout=True, gridspec_kw={"height_ratios": [2.2, 1]}
    )
    _shade(ax1, d.t, diag.hold_mask)
    y0 = d.y_offset
    ax1.plot(d.t, d.y + y0, color="0.2", lw=0.8, label="measured")
    ax1.plot(d.t, diag.y_nominal + y0, lw=1.3, label=f"nominal (held-out fit {diag.fit_before:.1f} %)")
    if diag.parameters:
        ax1.plot(
            d.t,
            diag.y_extended + y0,
            lw=1.3,
            ls="--",
            label=f"extended: {_cause_text(diag)} (fit {diag.fit_after:.1f} %)",
        )
    ax1.set_ylabel("y")
    ax1.set_title(title + "  (shaded: held-out samples)")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(True, alpha=0.3)
    if d.kind == "open":
        assert d.u is not None
        ax2.step(d.t, d.u + d.u_offset, where="post", lw=1, label="u (measured input)")
    else:
        assert d.r is not None
        ax2.plot(d.t, d.r + y0, "k--", lw=1, label="r")
        if d.u is not None:
            ax2.plot(d.t, d.u + d.u_offset, lw=0.8, label="u measured")
        if diag.u_nominal is not None:
            ax2.plot(d.t, diag.u_nominal + d.u_offset, lw=0.8, label="u nominal")
    ax2.set_xlabel("t [s]")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(True, alpha=0.3)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_residuals(diag: Diagnosis, path: Path) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(9, 6), constrained_layout=True, sharey="row")
    for j, (label, rt) in enumerate(
        (("nominal", diag.residual_nominal), ("extended", diag.residual_extended))
    ):
        b = rt["bound_99"]
        K = rt["max_lag"]
        ax = axes[0, j]
        ax.stem(np.arange(1, K + 1), rt["autocorrelation"][1:], basefmt=" ")
        ax.axhspan(-b, b, color="tab:blue", alpha=0.12)
        ax.set_title(f"{label}: residual autocorrelation")
        ax.grid(True, alpha=0.3)
        ax = axes[1, j]
        ax.stem(rt["cross_correlation_lags"], rt["cross_correlation"], basefmt=" ")
        ax.axhspan(-b, b, color="tab:blue", alpha=0.12)
        ax.set_title(f"{label}: cross-correlation with the input (99 % band)")
        ax.set_xlabel("lag [samples]")
        ax.grid(True, alpha=0.3)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def plot_candidates(diag: Diagnosis, path: Path) -> None:
    plt = pyplot()
    first = [c for c in diag.candidates if not c.base]
    labels = [
        (c.to_dict()["extension"] or ["re-fit only"])[0] + (", re-fitted" if c.plant is not None else "")
        for c in first
    ]
    fits = [c.fit_hold if math.isfinite(c.fit_hold) else np.nan for c in first]
    colors = ["tab:green" if c.significant else "tab:gray" for c in first]
    fig, ax = plt.subplots(figsize=(8, 4), constrained_layout=True)
    ax.barh(labels, fits, color=colors)
    ax.axvline(diag.fit_before, color="k", ls="--", lw=1, label=f"nominal {diag.fit_before:.1f} %")
    lo = np.nanmin([*fits, diag.fit_before])
    ax.set_xlim(max(-100.0, lo - 0.1 * (100 - lo) - 1), 100)
    ax.set_xlabel("held-out fit [%] (green: significant)")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(True, axis="x", alpha=0.3)
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def _cause_text(diag: Diagnosis) -> str:
    if not diag.parameters:
        return "none"
    return " + ".join(f"{k} {_fmt_param(k, v)}" for k, v in diag.parameters.items())


def _fmt_param(name: str, v: float) -> str:
    if name in ("dead_time", "lag", "sensor_lag"):
        return f"{v:.4g} s"
    if name == "gain":
        return f"x{v:.4g}"
    return f"{v:.4g}"


def fmt(v: Any, digits: int = 4) -> str:
    """:func:`fopidlab.text.fmt` at the report's default of four significant digits."""
    return text_fmt(v, digits)


def _refit_model(rf: dict[str, Any]) -> str:
    """The re-fitted nominal plant's coefficients in words."""
    if rf.get("kind") == "arx":
        return (
            f"a = {[round(x, 6) for x in rf['a']]}, b = {[round(x, 6) for x in rf['b']]}, "
            f"delay {rf['structure']['nk']} samples"
        )
    return (
        f"num = {[float(f'{x:.6g}') for x in rf['num']]}, den = {[float(f'{x:.6g}') for x in rf['den']]}, "
        f"delay {rf['delay']:.4g} s"
    )


def _explanation_table(ex: dict[str, Any]) -> str:
    """The three explanations' held-out fits, one line each (the best effect on the model as given, the
    re-fit only, the best effect with the model re-fitted), and which was chosen."""
    rows = []
    for key, what in (
        ("as_given", "best effect on the model as given"),
        ("refit_only", "re-fit only, no new effect"),
        ("effect_with_refit", "best effect with the model re-fitted"),
    ):
        r = ex.get(key)
        if r is not None:
            rows.append(
                f"{what}: {r['label']}, held-out fit {fmt(r['fit_heldout'])} %, "
                f"{r['parameters']} parameter(s){'' if r['significant'] else ' (not significant)'}"
            )
    chosen = ex.get("chosen") or "none of them"
    return f"chosen: **{chosen}**." + "".join(f"\n- {r}" for r in rows)


def _static_map_lines(sm: dict[str, Any]) -> list[str]:
    """The catch-all static maps (:mod:`fopidlab.diagnosis.staticmap`): their gain, their shape, and how
    much of it the best named static effect reaches."""
    if not sm or not sm.get("maps"):
        return []
    L = ["", "## Any static map (piecewise-linear catch-all)", ""]
    for m in sm["maps"]:
        kind = "Hammerstein, of the input" if m["side"] == "input" else "Wiener, of the model's output"
        r2 = m["resemblance_r2"][m["resembles"]]
        L.append(
            f"- {kind} ({len(m['knots'])} knots): held-out fit {fmt(m['fit_heldout_pct'])} %, SSE "
            f"{-100 * m['sse_reduction']:+.1f} % against the nominal; resembles **{m['resembles']}** "
            f"(R^2 {r2:.3f} of that shape on the map)"
        )
    ex = sm.get("explained")
    if ex:
        L.append(
            f"- the best named static effect, {ex['named_effect']}, reaches {100 * ex['fraction']:.0f} % of "
            f"the held-out SSE reduction of the best static map ({ex['map_side']} side)"
        )
    return L


def report_markdown(diag: Diagnosis, summary: dict[str, Any], name: str) -> str:
    d = diag.data
    L: list[str] = [f"# Model-discrepancy diagnosis: {name}", ""]
    L.append(
        f"Data: `{d.source}`, {d.n} samples every {d.dt:.6g} s ({d.t[-1]:.6g} s), "
        f"{'open loop (the measured input drives the model)' if d.kind == 'open' else 'closed loop (the model' + chr(39) + 's controller closes the loop on the measured reference)'}; "  # noqa: E501
        f"output offset {d.y_offset:.6g} removed, input offset {d.u_offset:.6g}"
        + (f"; {d.outliers} output dropouts replaced by the running median" if d.outliers else "")
        + ". "
        + (
            f"{len(d.starts)} records, each simulated from rest: fit on the first ({d.starts[1]} samples), "
            f"scored on the others, {int(diag.hold_mask.sum())} samples (held out)."
            if len(d.starts) > 1
            else "Fit on alternate blocks, scored on the other "
            f"{int(diag.hold_mask.sum())} samples (held out)."
        )
    )
    L.append("")
    L.append("## Finding")
    L.append("")
    if diag.refit is not None and not diag.refit.get("with_effects"):
        rf = diag.refit
        shift = diag.parameters.get("dead_time", 0.0)
        what = (
            f"a dead time of {shift:+.4g} s the nominal model lacks"
            if shift
            else "mis-estimated parameters (no new mechanism)"
        )
        L.append(
            f"**Cause: {what}, found by re-fitting the nominal model** ({rf['description']}; "
            f"{'re-fit only, no new effect' if diag.verdict != 'unexplained' else 'a partial explanation'})."
        )
        L.append("")
        L.append(
            f"Held-out fit (NRMSE, as MATLAB's `compare`): {diag.fit_before:.2f} % nominal -> "
            f"{diag.fit_after:.2f} % re-fitted (held-out SSE -{100 * rf['relative_improvement']:.1f} %, "
            f"p = {rf['p_value']:.2g}); the extended model written is the re-fitted one, {_refit_model(rf)}."
        )
    elif diag.verdict == "unexplained" and diag.partial:
        parts = [f"{k} ({EXTENSIONS[k].label} = {_fmt_param(k, v)})" for k, v in diag.parameters.items()]
        lead = " and ".join(parts) or "the re-fit"
        L.append(
            f"**Verdict: unexplained.** The best extension, {lead}, improves the held-out fit "
            f"significantly ({diag.fit_before:.2f} % -> {diag.fit_after:.2f} %), but explains the record "
            f"only in part: {diag.partial}. It is the lead, not the cause. The extended model's residuals "
            "point at:"
        )
        L.append("")
        for p in diag.pointers or ["nothing more specific than the failed whiteness test"]:
            L.append(f"- {p}")
    elif diag.verdict == "unexplained":
        rt = diag.residual_nominal
        L.append(
            "**Verdict: unexplained.** The nominal model's residuals fail MATLAB `resid`'s 99 % tests "
            f"(autocorrelation outside the band at {len(rt['autocorrelation_outside'])} of {rt['max_lag']} "
            f"lags, {rt['allowed_outside']} allowed by chance), and no extension of the catalogue improves "
            f"the held-out fit ({diag.fit_before:.2f} %) significantly. The residuals point at:"
        )
        L.append("")
        for p in diag.pointers or ["nothing more specific than the failed whiteness test"]:
            L.append(f"- {p}")
    elif not diag.parameters:
        L.append(
            "**Verdict: none.** The residuals pass MATLAB `resid`'s 99 % tests (white, uncorrelated with "
            "past inputs) and no extension of the catalogue improves the held-out fit significantly: the "
            f"nominal model explains the record up to noise (held-out fit {diag.fit_before:.2f} %)."
        )
    else:
        parts = [f"{k} ({EXTENSIONS[k].label} = {_fmt_param(k, v)})" for k, v in diag.parameters.items()]
        L.append(f"**Cause: {' and '.join(parts)}.**")
        L.append("")
        for k in diag.parameters:
            L.append(f"- {k}: {EXTENSIONS[k].description}.")
            iv = diag.intervals.get(k)
            if iv:
                side = [w for w, f in (("lower", iv["at_lower_bound"]), ("upper", iv["at_upper_bound"])) if f]
                L.append(
                    f"  95 % profile-likelihood interval [{iv['low']:.4g}, {iv['high']:.4g}]"
                    + (
                        f" -- reaches the {' and '.join(side)} end of the search range: only bounded by "
                        "the data on that side"
                        if side
                        else ""
                    )
                )
        L.append("")
        L.append(
            f"Held-out fit (NRMSE, as MATLAB's `compare`): {diag.fit_before:.2f} % nominal -> "
            f"{diag.fit_after:.2f} % "
            f"extended, a gain of {diag.gain:+.2f} points."
        )
        if diag.refit is not None:
            L.append("")
            L.append(
                f"Fitted with the nominal model's own parameters re-estimated ({diag.refit['description']}): "
                "the extended model written is the re-fitted one with the effects, "
                f"{_refit_model(diag.refit)}."
            )
        if diag.pointers:
            L.append("")
            L.append("What the extended model's residual still points at (not explained by the catalogue):")
            L.append("")
            L.extend(f"- {p}" for p in diag.pointers)
    if diag.identifiability:
        L.append("")
        L.append("What this record cannot pin down:")
        L.append("")
        L.extend(f"- {n['text']}" for n in diag.identifiability)
    if diag.explanation:
        L.append("")
        L.append(f"Parametric vs structural: {_explanation_table(diag.explanation)}")
    L.append("")
    for line in diag.steps:
        L.append(f"- {line}")
    L.extend(_static_map_lines(diag.static_map))
    L.append("")
    L.append("## What the nominal simulation gets wrong")
    L.append("")
    m = diag.metrics
    L.append("| samples | fit nominal [%] | fit extended [%] | RMSE nominal | RMSE extended |")
    L.append("|---|---|---|---|---|")
    for key in ("fit", "heldout", "all"):
        r = m[key]
        L.append(
            f"| {key} | {fmt(r['fit_nominal'])} | {fmt(r['fit_extended'])} | {fmt(r['rmse_nominal'])} | "
            f"{fmt(r['rmse_extended'])} |"
        )
    if "step" in m:
        st = m["step"]
        L.append("")
        L.append("| step response | overshoot [%] | rise time [s] | settling time (2 %) [s] |")
        L.append("|---|---|---|---|")
        for key in ("measured", "nominal", "extended"):
            r = st[key]
            L.append(
                f"| {key} | {fmt(r['overshoot_pct'])} | {fmt(r['rise_time'])} | {fmt(r['settling_time'])} |"
            )
    if "oscillation" in m:
        L.append("")
        L.append("| steady oscillation | amplitude | frequency [rad/s] |")
        L.append("|---|---|---|")
        for key in ("measured", "nominal", "extended"):
            r = m["oscillation"][key]
            L.append(
                f"| {key} | {fmt(r['amplitude']) if r else 'none'} | {fmt(r['frequency']) if r else 'none'} |"
            )
    L.append("")
    L.append("## Residual analysis (as MATLAB's `resid`)")
    L.append("")
    for label, rt in (("nominal", diag.residual_nominal), ("extended", diag.residual_extended)):
        L.append(
            f"- {label} model: autocorrelation outside the 99 % band (+-{rt['bound_99']:.3g}) at "
            f"{len(rt['autocorrelation_outside'])} of {rt['max_lag']} lags; "
            f"cross-correlation with the input at "
            f"{len(rt['cross_correlation_outside'])} of {2 * rt['max_lag'] + 1} lags."
        )
        for h in rt["suggestions"]:
            L.append(f"  - {h}")
    L.append("")
    L.append("## Candidates (each fitted on the fit blocks, scored on the held-out blocks)")
    L.append("")
    L.append(
        "| extension | on top of | parameter(s) | held-out fit [%] | SSE reduction | p-value | significant |"
    )
    L.append("|---|---|---|---|---|---|---|")
    for c in diag.candidates:
        dct = c.to_dict()
        params = ", ".join(f"{k} = {fmt(v)}" for k, v in dct["parameters"].items())
        red = f"{100 * c.rel_improvement:.1f} %" if math.isfinite(c.rel_improvement) else "n/a"
        ext = ", ".join(dct["extension"]) or "(re-fit only)"
        ext += ", model re-fitted" if dct["refit"] else ""
        L.append(
            f"| {ext} | {', '.join(dct['on_top_of']) or '-'} | {params} | "
            f"{fmt(c.fit_hold)} | {red} | {fmt(c.p_value, 2)} | {'yes' if c.significant else 'no'} |"
        )
    if diag.retune:
        rt = diag.retune
        L.append("")
        L.append("## Controller re-tuned on the extended model")
        L.append("")
        L.append(
            f"{rt['runner'].capitalize()} ({rt['algorithm']}, {rt['agents']} agents x "
            f"{rt['iterations']} iterations x "
            f"{rt['repeats']} run(s)) minimising {rt['cost']} of the extended model's step response over "
            f"{rt['horizon']:.6g} s."
        )
        L.append("")
        L.append("| controller | " + " | ".join(rt["parameters"]) + " | overshoot [%] | settling [s] |")
        L.append("|---|" + "---|" * (len(rt["parameters"]) + 2))
        for key in ("nominal_controller", "retuned_controller"):
            vals = " | ".join(fmt(rt[key][p], 5) for p in rt["parameters"])
            sp = rt["on_extended_model"][key]
            L.append(
                f"| {key.replace('_', ' ')} | {vals} | "
                f"{fmt(sp['overshoot_pct'])} | {fmt(sp['settling_time'])} |"
            )
        L.append("")
        L.append("(overshoot and settling time predicted on the extended model)")
    L.append("")
    L.append(
        "Files: `diagnosis.json`, `extended_model.yaml`, `compare.png`, `residuals.png`, `candidates.png`."
    )
    return "\n".join(L) + "\n"


def write_outputs(diag: Diagnosis, out_dir: Path, name: str) -> dict[str, Any]:
    """Write diagnosis.json, extended_model.yaml, report.md and the figures; return the summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = diagnosis_summary(diag, name)
    files = {
        k: out_dir / v
        for k, v in (
            ("json", "diagnosis.json"),
            ("yaml", "extended_model.yaml"),
            ("report", "report.md"),
            ("compare", "compare.png"),
            ("residuals", "residuals.png"),
            ("candidates", "candidates.png"),
        )
    }
    summary["files"] = [str(p) for p in files.values()]
    doc = extended_model_document(diag, name)
    header = (
        f"# Extended model written by `fopidlab diagnose` from {diag.data.source}.\n"
        f"# Cause: {diag.cause}; parameters: {json.dumps(jsonable(diag.parameters))}.\n"
        f"# Held-out fit {diag.fit_before:.2f} % -> {diag.fit_after:.2f} %.\n"
    )
    if diag.offset:
        header += f"# Output offset {diag.offset:.6g}: a measurement bias, not part of the loop below.\n"
    atomic_write(files["yaml"], header + yaml.safe_dump(jsonable(doc), sort_keys=False))
    atomic_write(files["report"], report_markdown(diag, summary, name))
    plot_compare(diag, files["compare"], name)
    plot_residuals(diag, files["residuals"])
    plot_candidates(diag, files["candidates"])
    # last: the record that lists the files (on a full disk a figure fails first and this is not written)
    atomic_write(files["json"], json.dumps(jsonable(summary), indent=2) + "\n")
    return jsonable(summary)


def compact_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """The headline of a diagnosis (what ``fopidlab run`` prints; the full record is diagnosis.json)."""
    out: dict[str, Any] = {
        "study": "diagnose",
        "name": summary["name"],
        "verdict": summary.get("verdict", "cause" if summary["parameters"] else "none"),
        "cause": summary["cause"] if isinstance(summary["cause"], str) else " + ".join(summary["cause"]),
        "parameters": summary["parameters"],
        "fit_before": summary["fit_before"],
        "fit_after": summary["fit_after"],
        "gain": summary["gain"],
    }
    if summary.get("mode") == "spec_match":
        out.pop("fit_before"), out.pop("fit_after"), out.pop("gain")
        b = summary["best"] or {}
        out["target"] = summary["target"]
        out["nominal"] = summary["nominal"]
        out["extended"] = {"overshoot_pct": b.get("overshoot_pct"), "settling_time": b.get("settling_time")}
    rt = summary.get("retune")
    if rt:
        out["retuned_controller"] = rt["retuned_controller"]
        out["retuned_on_extended"] = rt["on_extended_model"]["retuned_controller"]
    out["files"] = ", ".join(summary["files"])
    return out


def format_summary(summary: dict[str, Any]) -> list[str]:
    """Human-readable lines for a diagnosis summary (the CLI prints them)."""
    cause = summary["cause"]
    cause_txt = cause if isinstance(cause, str) else " + ".join(cause)
    # an unexplained record's effect is its lead, not its cause (the verdict line says which)
    head = "cause"
    if summary.get("verdict") == "unexplained":
        head = "unexplained, lead" if summary["parameters"] else "verdict"
    d = summary["data"]
    lines = [
        f"{summary['name']}: {d['kind']}-loop record {d['source']} "
        f"({d['samples']} samples, dt {fmt(d['dt'])} s)",
        f"  {head}: {cause_txt}"
        + (
            f" ({', '.join(f'{k} = {fmt(v, 5)}' for k, v in summary['parameters'].items())})"
            if summary["parameters"]
            else ""
        ),
        f"  held-out fit {fmt(summary['fit_before'], 5)} % -> {fmt(summary['fit_after'], 5)} % "
        f"(gain {fmt(summary['gain'], 4)} points)",
    ]
    st = summary["metrics"].get("step")
    if st:
        parts = []
        for key in ("measured", "nominal", "extended"):
            r = st[key]
            parts.append(f"{key} {fmt(r['overshoot_pct'])} % / {fmt(r['settling_time'])} s")
        lines.append("  overshoot / settling: " + "; ".join(parts))
    for s in summary["selection"]:
        lines.append(f"  {s}")
    lines.extend(f"  cannot pin down: {n['text']}" for n in summary.get("identifiability", []))
    if summary.get("verdict") == "unexplained":
        lines.extend(f"  the residual points at: {p}" for p in summary.get("pointers", []))
    rt = summary.get("retune")
    if rt:
        sp0 = rt["on_extended_model"]["nominal_controller"]
        sp1 = rt["on_extended_model"]["retuned_controller"]
        gains = ", ".join(f"{k} = {fmt(v, 5)}" for k, v in rt["retuned_controller"].items())
        lines.append(
            f"  re-tuned on the extended model ({rt['algorithm']}, {rt['cost']}): {gains}; "
            f"predicted overshoot "
            f"{fmt(sp0['overshoot_pct'])} -> {fmt(sp1['overshoot_pct'])} %"
            f", settling {fmt(sp0['settling_time'])} -> "
            f"{fmt(sp1['settling_time'])} s"
        )
    lines.append(f"  wrote {', '.join(summary['files'])}")
    return lines
