"""A plan in the operator's terms: is it good enough to fly, and what changed between two.

``gcs plan`` writes figures a planner reads (certainty R/R_max 0.632, fraction_distance_le_dmax
0.746, baselines named ``circle_20m_r37``). :func:`plan_verdict` turns plan.json's metrics
into the rows an operator judges before flying, each green / amber / red against the
mission's requirements:

* the share of the target photographed at the required GSD or finer (a point's finest view is
  within d_max, the distance at which the camera gives ``requirements.gsd_cm``:
  ``predicted.fraction_distance_le_dmax``, the report's "% of points <= GSD");
* the predicted completeness: the share of the target seen from at least
  ``requirements.views_per_point`` directions (the quality model's segments, paper Eq. 7);
* one model or not: the capture overlap graph's components (``metrics.connectivity``: one
  component is one SfM model; more, and COLMAP leaves pieces);
* minutes and batteries (sorties: :func:`gcs.mission_items.build_sorties` splits a plan at
  the usable flight time and the item limit);
* metres flown above each restricted label against its limit (L_sem), prohibited viewpoints;
* the safety check's verdict.

:func:`baseline_label` names the baselines as an operator reads them ("orbit: 37 m radius at
20 m, 100 photos"); :func:`compare` says what changed from one plan to another
("λ 1 → 0.5: +53 m, +15 photos, +1.2 min, certainty +0.016"). Pure functions of plain data.
"""

from __future__ import annotations

import math
import re

GOOD, WARN, BAD = "good", "warn", "bad"
_ORDER = {GOOD: 0, WARN: 1, BAD: 2}
# Thresholds of the colours. GSD and completeness: the share of the target below which the
# model has holes an operator would fly again for (amber), or that defeats the flight's
# purpose (red); the House plan of the paper's parameters is at 75 % / 70 %.
GSD_GOOD, GSD_WARN = 0.90, 0.70
COMPLETE_GOOD, COMPLETE_WARN = 0.80, 0.60
# One SfM model is what the flight is for; several, with one holding nearly all photos, is a
# model with a few loose photos (amber); a split in large parts is red.
MODEL_WARN_LARGEST = 0.90
# Restricted airspace: a plan that uses most of a limit leaves nothing for a follow-up.
RESTRICTED_WARN = 0.80


def worst(levels) -> str:
    return max(levels, key=lambda v: _ORDER[v], default=GOOD)


def _level(value: float, good: float, warn: float) -> str:
    return GOOD if value >= good else WARN if value >= warn else BAD


def _num(v) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) \
        and math.isfinite(v) else None


def required_gsd_cm(plan: dict) -> float | None:
    """The GSD the plan was planned for (cm): the camera's at d_max."""
    d = _num((plan.get("metrics", {}).get("predicted") or {}).get("d_max_m"))
    c = plan.get("camera") or {}
    try:
        return round(100.0 * d * c["sensor_width_mm"] / c["image_width_px"]
                     / c["focal_length_mm"], 2)
    except (KeyError, TypeError, ZeroDivisionError):
        return None


def plan_title(plan: dict) -> str:
    """What the operator calls a plan: "global, λ 1", "exploration survey at 60 m"."""
    planner = plan.get("planner") or "plan"
    if planner == "global":
        t = f"global, λ {plan['lambda']:g}" if _num(plan.get("lambda")) is not None \
            else "global"
        if _num(plan.get("frontier_budget_m")) is not None:
            t += f", budget {plan['frontier_budget_m']:.0f} m"
        return t
    if planner == "exploration":
        alt = _num((plan.get("exploration") or {}).get("altitude_m"))
        return "exploration survey" + (f" at {alt:.0f} m" if alt is not None else "")
    return {"nbv": "next-best-view (greedy)", "random": "random walk",
            "circle": "orbit"}.get(planner, planner)


def baseline_label(name: str, entry: dict) -> str:
    """A baseline as an operator reads it: ``circle_20m_r37`` → "orbit: 37 m radius at 20 m,
    100 photos" (planning.pipeline.run_baselines names them)."""
    n = _num(entry.get("images"))
    photos = f", {n:.0f} photos" if n is not None else ""
    m = re.fullmatch(r"circle_(\d+(?:\.\d+)?)m(?:_r(\d+(?:\.\d+)?))?", name)
    if m:
        alt, radius = m.group(1), m.group(2) or m.group(1)
        return f"orbit: {radius} m radius at {alt} m{photos}"
    if name == "nbv":
        return f"next-best-view (greedy){photos}"
    if name == "random":
        seeds = entry.get("seeds")
        return f"random walk{f' (mean of {seeds})' if seeds else ''}{photos}"
    return name + photos


def plan_verdict(plan: dict, *, views_per_point: int | None = None,
                 max_length_m: float | None = None, sorties: int | None = None,
                 completeness: float | None = None) -> dict:
    """The verdict on plan.json ``plan``: ``rows`` ({key, label, value, level, why}), the
    worst ``level`` and a ``headline``, and ``numbers`` (for :func:`compare`).

    ``views_per_point``, ``max_length_m``: the mission's requirements (None: unknown, the row
    says what the plan does without judging it); ``sorties``: the plan's sorties (batteries);
    ``completeness``: the share of surface points seen from ``views_per_point`` directions
    (plan_data.npz's ``surface_segments``; None: from the predicted figures for 2 or 3)."""
    m = plan.get("metrics") or {}
    pred = m.get("predicted") or {}
    rows: list[dict] = []

    def row(key, label, value, level, why=""):
        rows.append({"key": key, "label": label, "value": value, "level": level, "why": why})

    gsd = required_gsd_cm(plan)
    share = _num(pred.get("fraction_distance_le_dmax"))
    if share is not None and gsd is not None:
        med = _num(pred.get("median_gsd_cm"))
        row("gsd", "at the required GSD",
            f"{100 * share:.0f} % of the target at ≤ {gsd:g} cm GSD",
            _level(share, GSD_GOOD, GSD_WARN),
            (f"median {med:.1f} cm; " if med is not None else "")
            + f"green from {100 * GSD_GOOD:.0f} %, red below {100 * GSD_WARN:.0f} % "
              "(requirements.gsd_cm)")
    v = views_per_point
    if completeness is None and v in (2, 3):
        completeness = _num(pred.get(f"fraction_segments_ge_{v}"))
    cert = _num(pred.get("certainty"))
    if completeness is not None and v:
        row("complete", "predicted completeness",
            f"{100 * completeness:.0f} % of the target seen from ≥ {v} directions",
            _level(completeness, COMPLETE_GOOD, COMPLETE_WARN),
            (f"certainty R/R_max {cert:.3f}; " if cert is not None else "")
            + f"green from {100 * COMPLETE_GOOD:.0f} %, red below {100 * COMPLETE_WARN:.0f} % "
              "(requirements.views_per_point)")
    elif cert is not None:
        row("complete", "predicted completeness", f"certainty {cert:.3f} (R/R_max)", GOOD)
    con = m.get("connectivity") or {}
    comps = con.get("components")
    if isinstance(comps, int):
        images = m.get("images")
        if comps <= 1:
            row("model", "one model", f"yes: all {images} photos connect", GOOD,
                "the photos overlap in one chain (sequential matching)")
        else:
            largest = _num(con.get("largest_component_fraction")) or 0.0
            row("model", "one model", f"no: {comps} separate models, the largest with "
                f"{100 * largest:.0f} % of the photos",
                WARN if largest >= MODEL_WARN_LARGEST else BAD,
                "COLMAP reconstructs each part on its own")
    ft = _num(m.get("flight_time_s"))
    usable = _num((plan.get("vehicle") or {}).get("usable_flight_time_s"))
    if ft is not None:
        n = sorties if sorties is not None else (
            max(1, math.ceil(ft / usable)) if usable else None)
        value = f"{ft / 60:.1f} min" + (f", {n} {'battery' if n == 1 else 'batteries'}"
                                         if n is not None else "")
        row("time", "flight", value, GOOD if n in (None, 1) else WARN,
            (f"{usable / 60:.0f} min usable per battery; " if usable else "")
            + ("a battery swap between sorties" if n and n > 1 else "one sortie"))
    limits = {z.get("label"): _num(z.get("limit_m"))
              for z in ((plan.get("zones") or {}).get("restricted") or [])}
    used = m.get("restricted_length_m") or {}
    parts, levels = [], []
    for label, lim in sorted(limits.items(), key=lambda kv: str(kv[0])):
        metres = _num(used.get(label)) or 0.0
        if lim:
            frac = metres / lim
            levels.append(GOOD if frac <= RESTRICTED_WARN else WARN if frac <= 1.0 + 1e-6
                          else BAD)
        else:
            levels.append(GOOD if metres <= 1e-6 else BAD)
        parts.append(f"{label} {metres:.0f} of {lim or 0:.0f} m")
    prohibited = m.get("prohibited_viewpoints")
    if isinstance(prohibited, int) and prohibited > 0:
        parts.append(f"{prohibited} photo(s) over prohibited airspace")
        levels.append(BAD)
    if parts or limits or isinstance(prohibited, int):
        row("restricted", "restricted airspace", "; ".join(parts) or "none flown over",
            worst(levels), f"amber above {100 * RESTRICTED_WARN:.0f} % of a limit "
            "(airspace.restricted)")
    length = _num(m.get("path_length_m"))
    if length is not None:
        if max_length_m:
            row("length", "path", f"{length:.0f} m of {max_length_m:.0f} m",
                GOOD if length <= max_length_m + 1e-6 else BAD, "optimization.max_length_m")
        else:
            row("length", "path", f"{length:.0f} m", GOOD)
    safety = plan.get("safety") or {}
    if safety:
        reasons = list(safety.get("reasons") or [])
        if safety.get("safe"):
            row("safety", "safety", "checked against the proxy", GOOD)
        elif reasons and all(r.startswith("not checked") for r in reasons):
            row("safety", "safety", "not checked (no proxy yet): confirm the airspace is clear",
                WARN, "; ".join(reasons))
        else:
            row("safety", "safety", "unsafe: " + "; ".join(reasons or ["marked unsafe"]), BAD)
    level = worst(r["level"] for r in rows)
    headline = {GOOD: "meets the requirements", WARN: "flyable; check the amber rows",
                BAD: "does not meet the requirements"}[level]
    numbers = {"length_m": length, "images": _num(m.get("images")),
               "minutes": None if ft is None else ft / 60, "certainty": cert,
               "gsd_share": share, "completeness": completeness,
               "lambda": _num(plan.get("lambda")), "planner": plan.get("planner")}
    return {"level": level, "headline": headline, "rows": rows, "numbers": numbers}


def compare(a: dict, b: dict, title_a: str, title_b: str) -> dict:
    """What changed from plan A to plan B (their verdicts' ``numbers``): ``text`` ("λ 1 → 0.5:
    +53 m, +15 photos, +1.2 min, certainty +0.016, at GSD +2 %") and the ``deltas``."""
    def d(key):
        x, y = a.get(key), b.get(key)
        return None if x is None or y is None else y - x
    deltas = {k: d(k) for k in ("length_m", "images", "minutes", "certainty", "gsd_share",
                                "completeness")}
    if (a.get("planner") == b.get("planner") == "global" and a.get("lambda") is not None
            and b.get("lambda") is not None and a["lambda"] != b["lambda"]):
        head = f"λ {a['lambda']:g} → {b['lambda']:g}"
    else:
        head = f"{title_a} → {title_b}"
    parts = []
    for key, fmt in (("length_m", "{:+.0f} m"), ("images", "{:+.0f} photos"),
                     ("minutes", "{:+.1f} min"), ("certainty", "certainty {:+.3f}")):
        if deltas[key] is not None:
            parts.append(fmt.format(deltas[key]))
    for key, name in (("gsd_share", "at GSD"), ("completeness", "complete")):
        if deltas[key] is not None:
            parts.append(f"{name} {100 * deltas[key]:+.0f} %")
    return {"text": f"{head}: " + ", ".join(parts), "deltas": deltas}
