"""The report's plots (matplotlib, no display): one function per panel, each drawing into an
axes and coping with missing optional data by saying so; the summary PNG, the HTML's single
panels, and the frontier figure of ``gcs plan --frontier``."""

from __future__ import annotations

import io
import logging
from pathlib import Path

import numpy as np

from planning import labels as L
from planning.io_util import write_bytes
from planning.plan_file import PlanDir, Zones

from ..preview import PATH_RGB, PROHIBITED_RGB, RESTRICTED_RGB, SEGMENT_RGB

from .metrics import (
    NO_LABEL,
    baseline_rows,
    metrics_rows,
    path_length_m,
    traversed_label_lengths,
    warnings,
)

log = logging.getLogger(__name__)

MAP_MAX_POINTS = 150_000     # proxy points drawn on the map at most (every k-th beyond)


def _rgb(c: tuple[int, int, int]) -> tuple[float, float, float]:
    return (c[0] / 255, c[1] / 255, c[2] / 255)


def _empty(ax, title: str, why: str) -> None:
    ax.set_title(title)
    ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


# Colours of the plans compared with the report's own (that one is blue, its path magenta).
COMPARE_COLORS = ("tab:purple", "tab:brown", "tab:olive", "tab:pink", "tab:gray", "tab:orange")


def plan_name(pd: PlanDir) -> str:
    return f"{pd.path.resolve().name} ({pd.plan.planner or '?'})"


def _own_curve(pd: PlanDir) -> np.ndarray | None:
    """The (k, 2) certainty curve of the plan itself: curve_<planner>, else the only one."""
    c = pd.data.get(f"curve_{pd.plan.planner or ''}")
    if c is None:
        curves = [v for k, v in pd.data.items() if k.startswith("curve_")]
        c = curves[0] if len(curves) == 1 else None
    return c if c is not None and c.ndim == 2 and c.shape[1] == 2 and len(c) else None


def plot_certainty(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Certainty vs path length, planner and baselines (paper Fig. 7)."""
    title = "Certainty vs path length (Fig. 7)"
    planner = pd.plan.planner or "global"
    curves = {k[len("curve_"):]: v for k, v in pd.data.items()
              if k.startswith("curve_") and v.ndim == 2 and v.shape[1] == 2 and len(v)}
    styles = ["-", "--", ":", "-."]
    drawn = False
    for i, name in enumerate(sorted(curves, key=lambda n: (n != planner, n))):
        c = curves[name]
        own = name == planner
        ax.plot(c[:, 0], c[:, 1], styles[i % 4] if not own else "-", lw=2.5 if own else 1.5,
                color="tab:blue" if own else str(0.15 + 0.2 * (i % 4)), label=name)
        drawn = True
    for name, length, images, cert in baseline_rows(pd.doc):
        if np.isfinite(length) and np.isfinite(cert):
            own = name.endswith("(this plan)")
            ax.plot([length], [cert], "o" if own else "s", ms=7,
                    color="tab:blue" if own else "0.3",
                    label=None if drawn else name)
            drawn = True
    for j, o in enumerate(others):
        color = COMPARE_COLORS[j % len(COMPARE_COLORS)]
        c = _own_curve(o)
        if c is not None:
            ax.plot(c[:, 0], c[:, 1], "-", lw=2.5, color=color, label=plan_name(o))
        m = o.plan.metrics
        cert = (m.get("predicted") or {}).get("certainty")
        if isinstance(cert, (int, float)) and isinstance(m.get("path_length_m"), (int, float)):
            ax.plot([m["path_length_m"]], [cert], "o", ms=7, color=color,
                    label=None if c is not None else plan_name(o))
            drawn = True
        drawn = drawn or c is not None
    if not drawn:
        _empty(ax, title, "no certainty data")
        return
    ax.set_title(title)
    ax.set_xlabel("path length [m]")
    ax.set_ylabel("certainty R / R_max")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")


def _grouped_barh(ax, keys: list, names: list[str], series: list[tuple[str, str, np.ndarray]]
                  ) -> None:
    """Horizontal bars per key, one bar per series (label, colour, values) side by side."""
    y = np.arange(len(keys))
    h = 0.8 / len(series)
    for s_i, (label, color, vals) in enumerate(series):
        ax.barh(y - 0.4 + h * (s_i + 0.5), vals, height=h, color=color, edgecolor="black",
                lw=0.4, label=label)
    ax.set_yticks(y, names)
    ax.invert_yaxis()
    ax.legend(fontsize=7, loc="lower right")


def plot_ground_labels(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Proportions of traversed ground labels along the path (paper Fig. 9)."""
    title = "Traversed ground labels (Fig. 9)"
    lengths = _traversed(pd)
    if lengths is None:
        _empty(ax, title, "no proxy in plan_data.npz")
        return
    # Shares of the path's length: label areas are grown by the restricted margin and overlap
    # at their borders, so the bars may add up to more than 100 %.
    total = path_length_m(pd.path_enu)
    if total <= 0 or not lengths:
        _empty(ax, title, "path has no length")
        return
    more = [(o, _traversed(o)) for o in others]
    more = [(o, t) for o, t in more if t and path_length_m(o.path_enu) > 0]
    keys = sorted(lengths, key=lambda k: -lengths[k])
    keys += sorted({k for _, t in more for k in t} - set(keys))
    names = [L.name_of(k) if k != NO_LABEL else "no data" for k in keys]
    frac = [100 * lengths.get(k, 0.0) / total for k in keys]
    if more:
        series = [(plan_name(pd), "tab:blue", np.array(frac))]
        for j, (o, t) in enumerate(more):
            tot = path_length_m(o.path_enu)
            series.append((plan_name(o), COMPARE_COLORS[j % len(COMPARE_COLORS)],
                           np.array([100 * t.get(k, 0.0) / tot for k in keys])))
        _grouped_barh(ax, keys, names, series)
    else:
        colors = [_rgb(L.COLORS.get(k, (200, 200, 200))) if k != NO_LABEL else "white"
                  for k in keys]
        y = np.arange(len(keys))
        ax.barh(y, frac, color=colors, edgecolor="black", lw=0.5)
        for yi, f, k in zip(y, frac, keys):
            ax.text(f + 1, yi, f"{f:.0f} % ({lengths[k]:.0f} m)", va="center", fontsize=8)
        ax.set_yticks(y, names)
        ax.invert_yaxis()
    ax.set_xlim(0, 119)
    ax.set_xlabel("share of path length [%]")
    ax.set_title(title)


def _hist(ax, values: np.ndarray, bins, title: str, xlabel: str, lines=(), color="tab:blue",
          others: tuple[tuple[str, str, np.ndarray], ...] = ()) -> None:
    """Histogram in % of all surface points (unseen ones count in the total), with reference
    lines; ``others``: (name, colour, values) of compared plans, drawn as outlines."""
    v = np.asarray(values, dtype=np.float64)
    seen = v[np.isfinite(v)]
    unseen = int((~np.isfinite(v)).sum())
    if len(v) == 0:
        _empty(ax, title, "no surface data")
        return
    ax.hist(seen, bins=bins, weights=np.full(len(seen), 100.0 / len(v)), color=color,
            edgecolor="black", lw=0.4)
    for (x, label), ls in zip(lines, ("--", ":")):
        frac = 100.0 * np.mean(np.nan_to_num(v, nan=np.inf) <= x)
        ax.axvline(x, color="tab:red", lw=1.5, ls=ls, label=f"{label}: {frac:.0f} % of points <=")
    for name, c, ov in others:
        ov = np.asarray(ov, dtype=np.float64)
        if len(ov) == 0:
            continue
        os_ = ov[np.isfinite(ov)]
        label = name
        if lines:
            x, lname = lines[0]
            label += f": {100.0 * np.mean(np.nan_to_num(ov, nan=np.inf) <= x):.0f} % <= {lname}"
        ax.hist(os_, bins=bins, weights=np.full(len(os_), 100.0 / len(ov)), histtype="step",
                lw=2, color=c, label=label)
    if lines or others:
        ax.legend(fontsize=7, loc="center right")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("surface points [%]")
    if unseen:
        ax.text(0.98, 0.97, f"{unseen} unseen ({100 * unseen / len(v):.0f} %)",
                transform=ax.transAxes, ha="right", va="top", fontsize=8, color="0.3")


def _others_array(others: tuple[PlanDir, ...], key: str) -> tuple[tuple[str, str, np.ndarray], ...]:
    out = []
    for j, o in enumerate(others):
        a = o.array(key)
        if a is not None:
            out.append((plan_name(o), COMPARE_COLORS[j % len(COMPARE_COLORS)], a))
    return tuple(out)


def _traversed(pd: PlanDir) -> dict[int, float] | None:
    """Metres above each label: the planner's own figures (metrics.traversed_length_m, from
    its height field) where present, else the same accounting on the proxy here."""
    given = pd.plan.metrics.get("traversed_length_m")
    if isinstance(given, dict) and given:
        out: dict[int, float] = {}
        for name, metres in given.items():
            try:
                out[L.parse(str(name))] = float(metres)
            except (KeyError, TypeError, ValueError):
                continue
        if out:
            return out
    pts, lab = pd.array("proxy_points", (3,)), pd.array("proxy_labels")
    if pts is None or lab is None:
        return None
    return traversed_label_lengths(pd.path_enu, pts, lab)


def plot_segments(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Distinct observation segments per surface point (paper Fig. 10a)."""
    title = "Distinct observation segments (Fig. 10a)"
    seg = pd.array("surface_segments")
    if seg is None:
        _empty(ax, title, "no surface data")
        return
    seg = seg.astype(np.int64)
    more = [(n, c, a.astype(np.int64)) for n, c, a in _others_array(others, "surface_segments")]
    n_bins = max([4, int(seg.max()) + 1] + [int(a.max()) + 1 for _, _, a in more if a.size])
    counts = np.bincount(seg, minlength=n_bins)
    x = np.arange(n_bins)
    if more:
        w = 0.8 / (1 + len(more))
        ax.bar(x - 0.4 + w / 2, 100.0 * counts / len(seg), width=w, color="tab:blue",
               edgecolor="black", lw=0.4, label=f"{plan_name(pd)}: {100 * np.mean(seg >= 3):.0f} % >= 3")
        for j, (name, c, a) in enumerate(more):
            cnt = np.bincount(a, minlength=n_bins)
            ax.bar(x - 0.4 + w * (j + 1.5), 100.0 * cnt / max(len(a), 1), width=w, color=c,
                   edgecolor="black", lw=0.4, label=f"{name}: {100 * np.mean(a >= 3):.0f} % >= 3")
        ax.legend(fontsize=7, loc="upper right")
    else:
        colors = [_rgb(SEGMENT_RGB[min(i, 3)]) for i in x]
        ax.bar(x, 100.0 * counts / len(seg), color=colors, edgecolor="black", lw=0.4)
        ax.text(0.02, 0.97, f">= 3 segments: {100 * np.mean(seg >= 3):.0f} %",
                transform=ax.transAxes, ha="left", va="top", fontsize=9)
    ax.set_xticks(x)
    ax.set_title(title)
    ax.set_xlabel("segments seen from")
    ax.set_ylabel("surface points [%]")


def plot_angles(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Minimum observation angle per surface point (paper Fig. 10b)."""
    a = pd.array("surface_min_angle_deg")
    if a is None:
        _empty(ax, "Minimum observation angle (Fig. 10b)", "no surface data")
        return
    _hist(ax, a, np.arange(0, 91, 5), "Minimum observation angle (Fig. 10b)",
          "angle to the surface normal [deg]", lines=((15, "15°"), (30, "30°")),
          others=_others_array(others, "surface_min_angle_deg"))


def plot_distances(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Minimum observation distance per surface point with the d_max line (paper Fig. 10c)."""
    title = "Minimum observation distance (Fig. 10c)"
    d = pd.array("surface_min_distance_m")
    if d is None:
        _empty(ax, title, "no surface data")
        return
    more = _others_array(others, "surface_min_distance_m")
    d_max = (pd.plan.metrics.get("predicted") or {}).get("d_max_m")
    hi = max([np.nanmax(a) for _, _, a in ((None, None, d),) + more if np.isfinite(a).any()]
             or [1.0])
    if isinstance(d_max, (int, float)):
        hi = max(hi, d_max * 1.1)
    _hist(ax, d, np.linspace(0, hi, 25), title, "distance [m]",
          lines=(((d_max, "d_max"),) if isinstance(d_max, (int, float)) else ()), others=more)


def plot_gsd(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Achieved GSD per surface point (at the closest observation)."""
    from ..preview.scene import _required_gsd_cm

    g = pd.array("surface_gsd_cm")
    if g is None:
        _empty(ax, "Achieved GSD", "no surface data")
        return
    more = _others_array(others, "surface_gsd_cm")
    req = _required_gsd_cm(pd)
    hi = max([np.nanmax(a) for _, _, a in ((None, None, g),) + more if np.isfinite(a).any()]
             + [req * 1.2])
    _hist(ax, g, np.linspace(0, hi, 25), "Achieved GSD", "GSD [cm/px]",
          lines=((req, "required"),), color="tab:green", others=more)


def _in_frame_of(pd: PlanDir, other: PlanDir) -> np.ndarray:
    """The path of ``other`` in the ENU frame of ``pd`` (plans may have different origins)."""
    f0, f1 = pd.plan.frame, other.plan.frame
    if f0 == f1:
        return other.path_enu
    return f0.to_enu(*f1.to_geodetic(other.path_enu))


def plot_map(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    """Top-down map: proxy labels, zones, graph edges (w_sem), path, viewpoints, home."""
    from matplotlib.patches import Polygon

    pts, lab = pd.array("proxy_points", (3,)), pd.array("proxy_labels")
    if pts is not None and lab is not None:
        if len(pts) > MAP_MAX_POINTS:           # drawing time grows with the points
            k = int(np.ceil(len(pts) / MAP_MAX_POINTS))
            pts, lab = pts[::k], lab[::k]
        order = np.argsort(pts[:, 2])           # higher points drawn last, as seen from above
        size = float(np.clip(30000.0 / len(pts), 0.3, 12.0))    # dense clouds: small dots
        ax.scatter(pts[order, 0], pts[order, 1], c=L.colors_for(lab[order]) / 255.0, s=size,
                   marker="s", lw=0, rasterized=True)
        present = [k for k in np.unique(lab)]
        for k in present:
            ax.scatter([], [], color=_rgb(L.COLORS.get(int(k), (160, 160, 160))), marker="s",
                       label=L.name_of(int(k)))
    zones = pd.plan.zones or Zones()
    for kind, rgb, hatch in (("prohibited", PROHIBITED_RGB, "xx"),
                             ("restricted", RESTRICTED_RGB, "..")):
        for i, z in enumerate(getattr(zones, kind)):
            poly = np.asarray(z.polygon_enu, dtype=np.float64).reshape(-1, 2)
            if len(poly) < 3:
                continue
            lim = f" ≤ {z.limit_m:.0f} m" if kind == "restricted" and z.limit_m is not None \
                else ""
            ax.add_patch(Polygon(poly, closed=True, fill=False, edgecolor=_rgb(rgb), lw=2,
                                 hatch=hatch, label=(f"{kind} zone" if i == 0 else None)))
            c = poly.mean(0)
            ax.text(c[0], c[1], f"{z.label}{lim}", color=_rgb(rgb), fontsize=7,
                    ha="center", va="center", weight="bold")
    nodes, edges = pd.array("nodes_enu", (3,)), pd.array("edges", (2,))
    if nodes is not None and edges is not None:
        from matplotlib.collections import LineCollection

        w = pd.array("edge_w_sem")
        w = np.zeros(len(edges)) if w is None else np.asarray(w, float)
        t = w / w.max() if w.size and w.max() > 0 else np.zeros(len(edges))
        # Light grey where flying costs nothing semantically, towards red with w_sem (Fig. 8).
        rgba = np.c_[0.75 + 0.2 * t, 0.75 * (1 - t), 0.75 * (1 - t), 0.25 + 0.35 * t]
        order = np.argsort(t)                   # costly edges on top
        ax.add_collection(LineCollection(nodes[edges[order]][:, :, :2], colors=rgba[order],
                                         lw=0.4, zorder=1))
    path = pd.path_enu
    ax.plot(path[:, 0], path[:, 1], "-", color=_rgb(PATH_RGB), lw=2, label="path")
    for j, o in enumerate(others):
        op = _in_frame_of(pd, o)
        ax.plot(op[:, 0], op[:, 1], "--", lw=1.8, color=COMPARE_COLORS[j % len(COMPARE_COLORS)],
                label=f"path of {plan_name(o)}")
    xy, yaw, _ = pd.plan.captures()
    if len(xy):
        yaw = np.radians(yaw)
        ax.quiver(xy[:, 0], xy[:, 1], np.sin(yaw), np.cos(yaw), color="black", scale=30,
                  width=0.004, label=f"viewpoints ({len(xy)})")
    h = pd.plan.home_enu
    ax.plot([h[0]], [h[1]], "*", ms=14, color="tab:cyan", mec="black", label="home")
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title("Top-down map (ENU)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), framealpha=0.9)


def plot_metrics_table(ax, pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> None:
    rows = metrics_rows(pd.doc)
    ax.axis("off")
    ax.set_title("Plan metrics")
    if rows:
        t = ax.table(cellText=[[a, b] for a, b in rows], colWidths=[0.55, 0.45], loc="upper center",
                     cellLoc="left")
        t.auto_set_font_size(False)
        t.set_fontsize(8)
        t.scale(1.0, 1.15)


_PANELS = (("metrics", plot_metrics_table), ("map", plot_map), ("certainty", plot_certainty),
           ("ground_labels", plot_ground_labels), ("segments", plot_segments),
           ("angles", plot_angles), ("distances", plot_distances), ("gsd", plot_gsd))


def summary_png(pd: PlanDir, others: tuple[PlanDir, ...] = ()) -> bytes:
    """The one-page summary figure (report.png) as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(20, 13), dpi=90, layout="constrained")
    gs = fig.add_gridspec(3, 4)
    axes = {"map": fig.add_subplot(gs[0:2, 0:2]), "metrics": fig.add_subplot(gs[2, 0:2]),
            "certainty": fig.add_subplot(gs[0, 2]), "ground_labels": fig.add_subplot(gs[0, 3]),
            "segments": fig.add_subplot(gs[1, 2]), "angles": fig.add_subplot(gs[1, 3]),
            "distances": fig.add_subplot(gs[2, 2]), "gsd": fig.add_subplot(gs[2, 3])}
    for name, fn in _PANELS:
        fn(axes[name], pd, others)
    title = f"Plan report: {pd.path.resolve().name}"
    if others:
        title += " compared with " + ", ".join(plan_name(o) for o in others)
    warn = warnings(pd.doc)
    lines = ["warning: " + "; ".join(warn)] if warn else []
    lines += [f"warning ({plan_name(o)}): " + "; ".join(w) for o in others
              if (w := warnings(o.doc))]
    fig.suptitle("\n".join([title, *lines]), fontsize=15 if not others else 13,
                 color="black" if not lines else "darkred")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# Fixed margins for the single-panel figures of the HTML (left, right): a layout engine would
# measure every text box and costs more than the drawing itself.
_MARGINS = {plot_ground_labels: (0.24, 0.97), plot_map: (0.09, 0.78)}


def panel(fn, pd: PlanDir, fmt: str, size=(6.4, 4.2), others: tuple[PlanDir, ...] = ()
           ) -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=100)
    left, right = _MARGINS.get(fn, (0.12, 0.97))
    fig.subplots_adjust(left=left, right=right, bottom=0.12, top=0.92)
    fn(fig.add_subplot(), pd, others)
    buf = io.BytesIO()
    # No RDF metadata block in the SVG: the file names nothing outside itself.
    meta = {"Creator": None, "Date": None, "Format": None, "Type": None} if fmt == "svg" else {}
    fig.savefig(buf, format=fmt, metadata=meta)
    return buf.getvalue()


def frontier_png(data: dict) -> bytes:
    """Certainty vs path length of the frontier's plans (one point per length budget, joined),
    the chosen plan and next-best-view's curve (the report's Fig. 7 with the global planner as
    a curve of plans). ``data``: DIR/frontier/frontier.json."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.2), dpi=100)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.12, top=0.92)
    ax = fig.add_subplot()
    rows = data.get("frontier") or []
    if rows:
        ax.plot([r["path_length_m"] for r in rows], [r["certainty"] for r in rows], "o-",
                lw=2.5, color="tab:blue", label="global, one plan per budget")
    nbv = np.asarray(data.get("nbv_curve") or [], float).reshape(-1, 2)
    if len(nbv):
        ax.plot(nbv[:, 0], nbv[:, 1], "--", color="0.35", label="next-best-view (prefixes)")
    ch = data.get("chosen")
    if ch:
        ax.plot([ch["path_length_m"]], [ch["certainty"]], "*", ms=14, color="tab:red",
                label=f"chosen plan (λ = {ch.get('lambda', '?')})")
    ax.set_title("Certainty vs path length: the frontier")
    ax.set_xlabel("path length [m]")
    ax.set_ylabel("certainty R / R_max")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def write_frontier_figure(path: Path, data: dict) -> Path:
    """Write :func:`frontier_png` to ``path`` (atomically)."""
    write_bytes(Path(path), frontier_png(data))
    return Path(path)
