"""The report page: one HTML document, styles and figures inline (see :mod:`fopidlab.runreport`)."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
import platform
from typing import TYPE_CHECKING, Any

from fopidlab.runreport.collect import MAX_ROWS
from fopidlab.runreport.figures import comparison_figures, figures_of, is_record
from fopidlab.version import __version__

if TYPE_CHECKING:
    import pandas as pd

    from fopidlab.runreport.collect import RunFolder

__all__ = ["render"]

#: rows of a table in the side-by-side comparison
SIDE_ROWS = 30

STYLE = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:0;color:#1d2330;background:#f6f7f9}
header{background:#1d2330;color:#fff;padding:14px 28px}header h1{margin:0;font-size:20px}
header p{margin:4px 0 0;color:#c9cfdb;font-size:13px}
main{padding:10px 28px 40px}section.run,section.compare{background:#fff;border:1px solid #dde1e8;
border-radius:6px;margin:18px 0;padding:8px 20px 16px}
h2{font-size:18px;border-bottom:1px solid #e4e7ee;padding-bottom:6px}h3{font-size:15px;margin:18px 0 6px}
.kind{display:inline-block;font-size:12px;background:#e8eefc;color:#1f4fb8;border-radius:10px;
padding:1px 9px;margin-left:8px;vertical-align:middle}
table{border-collapse:collapse;font-size:12px;margin:4px 0 8px}th,td{border:1px solid #dde1e8;
padding:3px 7px;text-align:right;white-space:nowrap}th{background:#f0f2f6;position:sticky;top:0}
td.l,th.l{text-align:left}tr:nth-child(even) td{background:#fafbfc}
.scroll{max-height:420px;overflow:auto;max-width:100%;border:1px solid #eef0f4}
figure{margin:10px 0;max-width:900px}figure svg,figure img{max-width:100%;height:auto}
figcaption{font-size:12px;color:#5a6273}pre{background:#f4f5f8;padding:8px 12px;font-size:12px;
overflow:auto;max-height:360px}.note{font-size:12px;color:#5a6273}
.side{display:flex;gap:16px;overflow-x:auto}.side>div{flex:0 0 auto}
nav a{margin-right:14px;font-size:13px}
"""

CHECK = """
(function () {
  var body = document.body;
  body.dataset.tables = document.querySelectorAll("table").length;
  body.dataset.figures = document.querySelectorAll("figure").length;
  document.querySelectorAll("img").forEach(function (im) {
    var fail = function () { console.error("report: image " + im.alt + " does not decode"); };
    if (im.complete && im.naturalWidth === 0) { fail(); } else { im.addEventListener("error", fail); }
  });
})();
"""


def _esc(value: Any) -> str:
    return html.escape(str(value), quote=True)


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return _esc(value)


def table_html(frame: pd.DataFrame, name: str, max_rows: int = MAX_ROWS) -> str:
    """A DataFrame as an HTML table (numbers right-aligned, text left), cut at ``max_rows`` rows."""
    from pandas.api.types import is_numeric_dtype

    text = {c: not is_numeric_dtype(frame[c]) for c in frame.columns}
    head = "".join(f'<th class="{"l" if text[c] else ""}">{_esc(c)}</th>' for c in frame.columns)
    rows = []
    for row in frame.head(max_rows).itertuples(index=False):
        cells = "".join(
            f'<td class="{"l" if text[c] else ""}">{_cell(v)}</td>'
            for c, v in zip(frame.columns, row, strict=True)
        )
        rows.append(f"<tr>{cells}</tr>")
    cut = "" if len(frame) <= max_rows else f'<p class="note">first {max_rows} of {len(frame)} rows</p>'
    return (
        f'<div class="scroll"><table data-table="{_esc(name)}"><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(rows)}</tbody></table></div>{cut}"
    )


def _pairs(d: dict[str, str], name: str) -> str:
    rows = "".join(f'<tr><th class="l">{_esc(k)}</th><td class="l">{_esc(v)}</td></tr>' for k, v in d.items())
    return f'<table data-table="{_esc(name)}"><tbody>{rows}</tbody></table>'


def _config_text(config: Any) -> str:
    import yaml

    try:
        return yaml.safe_dump(config, sort_keys=False, default_flow_style=None, width=100)
    except yaml.YAMLError:
        return repr(config)


def _run_section(run: RunFolder, i: int, counts: dict[str, int]) -> str:
    kind = f'<span class="kind">{_esc(run.kind)}</span>'
    out = [f'<section class="run" id="run{i}"><h2>{_esc(run.name)}{kind}</h2>']
    out.append(f'<p class="note">{_esc(run.path)}</p>')
    out.append("<h3>Headline</h3>" + _pairs(run.headline(), f"run{i}-headline"))
    out.append("<h3>Provenance</h3>" + _pairs(run.provenance, f"run{i}-provenance"))
    counts["tables"] += 2
    out.append("<h3>Config</h3>")
    if run.config is None:
        out.append('<p class="note">the folder records no config</p>')
    else:
        out.append(f"<pre>{_esc(_config_text(run.config))}</pre>")
    figs = figures_of(run, f"r{i}")
    if figs or run.pngs:
        out.append("<h3>Figures</h3>")
    for caption, svg in figs:
        out.append(
            f'<figure data-figure="{_esc(caption)}">{svg}<figcaption>{_esc(caption)}</figcaption></figure>'
        )
    for name, data in run.pngs.items():
        b64 = base64.b64encode(data).decode("ascii")
        out.append(
            f'<figure data-figure="{_esc(name)}"><img alt="{_esc(name)}" src="data:image/png;base64,{b64}">'
            f"<figcaption>{_esc(name)} (the run's own figure)</figcaption></figure>"
        )
    counts["figures"] += len(figs) + len(run.pngs)
    shown = {n: f for n, f in run.tables.items() if not is_record(f)}
    if shown:
        out.append("<h3>Tables</h3>")
    for name, frame in shown.items():
        out.append(f"<h4>{_esc(name)}</h4>" + table_html(frame, f"run{i}-{name}"))
        counts["tables"] += 1
    records = [n for n, f in run.tables.items() if is_record(f)]
    if records:
        out.append(
            f'<p class="note">time records shown as figures, not tables: {_esc(", ".join(records))}</p>'
        )
    if run.skipped:
        out.append(f'<p class="note">not shown: {_esc("; ".join(run.skipped))}</p>')
    out.append("</section>")
    return "\n".join(out)


def _comparison(runs: list[RunFolder], counts: dict[str, int]) -> str:
    heads = [r.headline() for r in runs]
    labels: list[str] = []
    for h in heads:
        labels += [k for k in h if k not in labels]
    head = '<th class="l"></th>' + "".join(
        f'<th class="l">{_esc(r.name)} ({_esc(r.kind)})</th>' for r in runs
    )
    rows = "".join(
        f'<tr><th class="l">{_esc(k)}</th>'
        + "".join(f'<td class="l">{_esc(h.get(k, ""))}</td>' for h in heads)
        + "</tr>"
        for k in labels
    )
    out = [
        '<section class="compare" id="compare"><h2>Side by side</h2>',
        f'<div class="scroll"><table data-table="comparison"><thead><tr>{head}</tr></thead>'
        f"<tbody>{rows}</tbody></table></div>",
    ]
    counts["tables"] += 1
    for caption, svg in comparison_figures(runs):
        out.append(
            f'<figure data-figure="{_esc(caption)}">{svg}<figcaption>{_esc(caption)}</figcaption></figure>'
        )
        counts["figures"] += 1
    common: list[str] = []
    for r in runs:
        common += [n for n, f in r.tables.items() if not is_record(f) and n not in common]
    for name in common:
        having = [(i, r) for i, r in enumerate(runs) if name in r.tables]
        if len(having) < 2:
            continue
        out.append(f'<h3>{_esc(name)}</h3><div class="side">')
        for i, r in having:
            side = table_html(r.tables[name], f"cmp-{i}-{name}", SIDE_ROWS)
            out.append(f'<div><p class="note">{_esc(r.name)}</p>{side}</div>')
            counts["tables"] += 1
        out.append("</div>")
    out.append("</section>")
    return "\n".join(out)


def render(runs: list[RunFolder]) -> tuple[str, dict[str, int]]:
    """The page of ``runs`` and its counts (``tables``, ``figures``)."""
    counts = {"tables": 0, "figures": 0}
    when = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    title = runs[0].name if len(runs) == 1 else f"{len(runs)} runs compared"
    nav = "".join(f'<a href="#run{i}">{_esc(r.name)}</a>' for i, r in enumerate(runs))
    body = []
    if len(runs) > 1:
        nav = '<a href="#compare">side by side</a>' + nav
        body.append(_comparison(runs, counts))
    body += [_run_section(r, i, counts) for i, r in enumerate(runs)]
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>fopidlab report: {_esc(title)}</title><style>{STYLE}</style></head>
<body><header><h1>fopidlab report: {_esc(title)}</h1>
<p>made {when} by fopidlab {_esc(__version__)} on {_esc(platform.node())}
({_esc(platform.platform())})</p></header>
<main><nav>{nav}</nav>
{chr(10).join(body)}
</main><script>{CHECK}</script></body></html>
"""
    return page, counts
