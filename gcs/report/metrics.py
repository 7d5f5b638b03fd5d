"""The report's figures as numbers: the metrics table's rows, warnings, baselines, and the
metres flown above each label for plans that lack the planner's own accounting."""

from __future__ import annotations


import numpy as np

from planning.proxy.heightfield import HeightField
from planning.proxy.model import ProxyModel
from planning.tolerances import RESTRICTED_MARGIN_M


NO_LABEL = -1                # "no data": path over cells outside the proxy's extent


def path_length_m(path_enu: np.ndarray) -> float:
    """3D length of a polyline (P, 3)."""
    p = np.asarray(path_enu, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def traversed_label_lengths(path_enu: np.ndarray, proxy_points: np.ndarray,
                            proxy_labels: np.ndarray) -> dict[int, float]:
    """Label -> metres of path above it (paper Fig. 9), for plans whose plan.json lacks the
    planner's own ``metrics.traversed_length_m``; NO_LABEL = metres outside the proxy.

    Not a second accounting: a height field of the proxy around the path and
    :meth:`planning.proxy.heightfield.HeightField.label_lengths`, the planner's own function
    (3D length over each label's area grown by the restricted margin). Grown areas overlap at
    label borders, so the figures may sum to more than the path length."""
    path = np.asarray(path_enu, dtype=np.float64).reshape(-1, 3)
    pts = np.asarray(proxy_points, dtype=np.float64).reshape(-1, 3)
    if len(path) < 2 or len(pts) == 0:
        return {NO_LABEL: path_length_m(path)} if len(path) >= 2 else {}
    pad = RESTRICTED_MARGIN_M + 2.0
    field = HeightField.from_proxy(ProxyModel(pts, np.asarray(proxy_labels, np.uint8)),
                                   path[:, :2].min(axis=0) - pad, path[:, :2].max(axis=0) + pad)
    labels = [int(k) for k in np.unique(proxy_labels)]
    masks = [field.restricted_area(k) & field.mapped for k in labels] + [~field.mapped]
    metres = field.mask_lengths(path[:-1], path[1:], masks).sum(axis=0)
    return {k: float(v) for k, v in zip(labels + [NO_LABEL], metres) if v > 0}


def restricted_limits(plan: dict) -> dict[str, float]:
    """Label name -> L_sem (m): from the zones, else from an imported plan's "airspace"."""
    limits = {z.get("label"): z.get("limit_m")
              for z in ((plan.get("zones") or {}).get("restricted") or [])
              if isinstance(z.get("limit_m"), (int, float))}
    for name, lim in ((plan.get("airspace") or {}).get("restricted") or {}).items():
        if isinstance(lim, (int, float)):
            limits.setdefault(name, float(lim))
    return limits


def metrics_rows(plan: dict) -> list[tuple[str, str]]:
    """(name, value) rows of the metrics table; absent optional keys are left out."""
    m = plan.get("metrics", {})
    pred = m.get("predicted") or {}
    rows: list[tuple[str, str]] = []

    def add(name: str, value, fmt: str = "{:.1f}", unit: str = "") -> None:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            rows.append((name, fmt.format(value) + (f" {unit}" if unit else "")))
        elif isinstance(value, str):
            rows.append((name, value))

    add("planner", plan.get("planner"))
    add("lambda", plan.get("lambda"), "{:g}")
    add("path length", m.get("path_length_m"), unit="m")
    add("images", m.get("images"), "{:d}")
    ft = m.get("flight_time_s")
    if isinstance(ft, (int, float)):
        rows.append(("flight time (estimate)", f"{ft:.0f} s ({ft / 60:.1f} min)"))
    limits = restricted_limits(plan)
    for label, metres in sorted((m.get("restricted_length_m") or {}).items()):
        lim = limits.get(label)
        extra = f" (limit {lim:.1f} m)" if isinstance(lim, (int, float)) else ""
        rows.append((f"flown above {label}", f"{metres:.1f} m{extra}"))
    add("prohibited viewpoints", m.get("prohibited_viewpoints"), "{:d}")
    add("predicted certainty R/R_max", pred.get("certainty"), "{:.3f}")
    if isinstance(pred.get("R"), (int, float)) and isinstance(pred.get("R_max"), (int, float)):
        rows.append(("reconstructability R", f"{pred['R']:.1f} of {pred['R_max']:.0f}"))
    for key, name in (("fraction_segments_ge_3", "surface points seen from >= 3 segments"),
                      ("fraction_angle_le_15", "min. observation angle <= 15 deg"),
                      ("fraction_angle_le_30", "min. observation angle <= 30 deg"),
                      ("fraction_distance_le_dmax", "min. distance <= d_max")):
        v = pred.get(key)
        if isinstance(v, (int, float)):
            rows.append((name, f"{100 * v:.1f} %"))
    add("d_max (required GSD)", pred.get("d_max_m"), unit="m")
    con = m.get("connectivity") or {}
    if isinstance(con.get("components"), int):
        extra = (f", {con['repair_images']} transit photo(s) added"
                 if con.get("repair_images") else "")
        rows.append(("predicted SfM models (sequential matching)",
                     f"{con['components']} (window {con.get('window')}, >= "
                     f"{con.get('min_shared_points')} shared points{extra})"))
    t = m.get("timings_s") or {}
    if t:
        top = sorted(t.items(), key=lambda kv: -kv[1])[:3]
        rows.append(("planning time", f"{sum(t.values()):.1f} s (" + ", ".join(
            f"{k} {v:.1f}" for k, v in top) + (", ..." if len(t) > 3 else "") + ")"))
    return rows


def warnings(plan: dict) -> list[str]:
    """Safety findings an operator must see first: prohibited viewpoints, L_sem exceeded."""
    m = plan.get("metrics", {})
    out = []
    n = m.get("prohibited_viewpoints")
    if isinstance(n, int) and n > 0:
        out.append(f"{n} viewpoint(s) in prohibited airspace")
    limits = restricted_limits(plan)
    for label, metres in sorted((m.get("restricted_length_m") or {}).items()):
        lim = limits.get(label)
        if isinstance(lim, (int, float)) and metres > lim + 1e-6:
            out.append(f"{metres:.1f} m flown above {label}, over its limit of {lim:.1f} m")
    return out


def baseline_rows(plan: dict) -> list[tuple[str, float, int, float]]:
    """(name, path length m, images, certainty) of the plan itself and each baseline."""
    m = plan.get("metrics", {})
    rows = [(f"{plan.get('planner', 'plan')} (this plan)", m.get("path_length_m", np.nan),
             m.get("images", 0), (m.get("predicted") or {}).get("certainty", np.nan))]
    for name, b in sorted((m.get("baselines") or {}).items()):
        if isinstance(b, dict):
            rows.append((name, b.get("path_length_m", np.nan), b.get("images", 0),
                         b.get("certainty", np.nan)))
    return rows
