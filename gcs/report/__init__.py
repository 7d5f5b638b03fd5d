"""Quality report of a plan directory: DIR/report.html (self-contained) and DIR/report.png.

What the operator reads before flying (plots after the paper, §4.1):

- the metrics table: path length, images, flight time, metres flown above each restricted label
  (against its limit L_sem), prohibited viewpoints (must be 0), predicted certainty R/R_max, and
  the baselines when they were computed;
- certainty vs path length along each flown path, planner and baselines (Fig. 7);
- the share of the path flown above each label (Fig. 9; the planner's accounting: 3D metres over
  each label's area grown by the restricted margin, so shares overlap at label borders);
- per surface point: distinct observation segments, minimum observation angle and minimum
  observation distance with the d_max line (Fig. 10), and the achieved GSD;
- a top-down map of the proxy labels, zones, camera graph, path and viewpoints.

Every panel copes with missing optional keys (no baselines, no graph, no surface data) by
saying so in the panel. The HTML embeds the plots as inline SVG (the map as PNG): no network.
"""

from __future__ import annotations

import base64
import html
import logging
from pathlib import Path

from planning.io_util import write_bytes, write_text
from planning.plan_file import PlanDir, read_plan_dir

from .figures import _PANELS, panel, plan_name, plot_map, summary_png, write_frontier_figure
from .metrics import baseline_rows, metrics_rows, warnings

log = logging.getLogger(__name__)

# What other modules use: write_report, write_frontier_figure (gcs plan), metrics_rows and
# warnings (tests, gcs import-plan's summary).
__all__ = ["comparison_rows", "metrics_rows", "report_html", "warnings", "write_frontier_figure",
           "write_report"]


def _fmt(v, fmt: str) -> str:
    return fmt.format(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else "–"


def _pct(v) -> str:
    return _fmt(100 * v, "{:.0f} %") if isinstance(v, (int, float)) else "–"


def comparison_rows(plans: list[PlanDir]) -> list[list[str]]:
    """Header and one row per plan of the side-by-side table (the report's plan first)."""
    head = ["plan", "length [m]", "images", "flight time [s]", "certainty", ">= 3 segments",
            "angle <= 15°", "distance <= d_max", "prohibited viewpoints", "flown above"]
    rows = [head]
    for p in plans:
        m = p.plan.metrics
        pr = m.get("predicted") or {}
        above = ", ".join(f"{k} {v:.0f} m" for k, v in
                          sorted((m.get("restricted_length_m") or {}).items())) or "–"
        rows.append([plan_name(p), _fmt(m.get("path_length_m"), "{:.0f}"),
                     _fmt(m.get("images"), "{:.0f}"), _fmt(m.get("flight_time_s"), "{:.0f}"),
                     _fmt(pr.get("certainty"), "{:.3f}"), _pct(pr.get("fraction_segments_ge_3")),
                     _pct(pr.get("fraction_angle_le_15")),
                     _pct(pr.get("fraction_distance_le_dmax")),
                     _fmt(m.get("prohibited_viewpoints"), "{:d}"), above])
    return rows


def report_html(pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> str:
    """report.html text: metrics and baseline tables, inline SVG plots, the map as PNG."""
    esc = html.escape
    rows = "".join(f"<tr><th>{esc(a)}</th><td>{esc(b)}</td></tr>" for a, b in
                   metrics_rows(pd.doc))
    baselines = (pd.plan.metrics.get("baselines") or {})

    def safety(name: str) -> str:
        b = baselines.get(name)
        if not isinstance(b, dict) or "safe" not in b:
            return ""
        return "yes" if b["safe"] else f'<span class="warn">no</span> {esc(b.get("unsafe_reason", ""))}'

    base = "".join(
        f"<tr><th>{esc(n)}</th><td>{l:.1f}</td><td>{i:.0f}</td><td>{c:.3f}</td>"
        f"<td>{safety(n)}</td></tr>" for n, l, i, c in baseline_rows(pd.doc))
    compare = ""
    if others:
        head, *body = comparison_rows([pd, *others])
        compare = ('<table id="comparison"><caption>Compared plans</caption><tr>'
                   + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr>"
                   + "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>"
                             for r in body) + "</table>")
        for o in others:
            compare += "".join(f'<p class="warn">warning ({esc(plan_name(o))}): {esc(w)}</p>'
                               for w in warnings(o.doc))
    parts = []
    for name, fn in _PANELS[2:]:
        svg = panel(fn, pd, "svg", others=others).decode("utf-8")
        svg = svg[svg.find("<svg"):]           # drop the XML prolog / doctype
        parts.append(f'<figure id="{name}">{svg}<figcaption>{esc(fn.__doc__ or "")}'
                     "</figcaption></figure>")
    png = base64.b64encode(panel(plot_map, pd, "png", size=(10, 8), others=others)
                           ).decode("ascii")
    warn = "".join(f'<p class="warn">warning: {esc(w)}</p>' for w in warnings(pd.doc))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Plan report {esc(pd.path.name)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; }}
table {{ border-collapse: collapse; margin: 0 2em 1em 0; display: inline-table;
         vertical-align: top; }}
th, td {{ border: 1px solid #bbb; padding: 3px 8px; text-align: left; }}
figure {{ display: inline-block; margin: 0.5em; vertical-align: top; }}
figcaption {{ font-size: 0.85em; color: #555; max-width: 36em; }}
.warn {{ color: #b00; font-weight: bold; }}
</style></head><body>
<h1>Plan report: {esc(str(pd.path.resolve()))}</h1>
{warn}
<table id="metrics"><caption>Plan metrics</caption>{rows}</table>
<table id="baselines"><caption>Plan and baselines</caption>
<tr><th>path</th><th>length [m]</th><th>images</th><th>certainty</th><th>safe</th></tr>{base}
</table>
{compare}
<figure id="map"><img alt="top-down map" src="data:image/png;base64,{png}">
<figcaption>{esc(plot_map.__doc__ or "")}</figcaption></figure>
{"".join(parts)}
</body></html>
"""


def write_report(plan_dir: Path, compare: tuple[Path, ...] = ()) -> tuple[Path, Path]:
    """Write DIR/report.html and DIR/report.png (atomically); returns both paths.

    ``compare``: other plan directories (e.g. an imported Structure Scan, a semantic variant)
    drawn into the same plots and a side-by-side table (paper Figs. 7, 9, 10 compare paths).
    """
    pd = read_plan_dir(plan_dir)
    others = tuple(read_plan_dir(c) for c in compare)
    html_path, png_path = pd.path / "report.html", pd.path / "report.png"
    text = report_html(pd, others)
    png = summary_png(pd, others)
    write_text(html_path, text)
    write_bytes(png_path, png)
    log.info("wrote %s and %s", html_path, png_path)
    return html_path, png_path
