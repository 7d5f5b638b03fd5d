#!/usr/bin/env python3
"""Planner benchmark on the embedded House (paper §4.1.1–4.1.2, Fig. 7, Table 2).

Prints path length, images, certainty R(T)/J and stage timings for λ ∈ {0.1, 0.5, 1, 2} and
the baselines (random over N seeds, NBV, orbits), node/edge counts for NS / B / BS / BCS, the
solver against a 10× longer search (effort 10), and peak memory. Figures, not a test:

    .venv/bin/python tools/bench_plan.py [--mission missions/house.toml] [--seeds 50]
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planning.config import load_mission  # noqa: E402
from planning.pipeline import (evaluate, make_plan, plan_circle, plan_global, plan_nbv,  # noqa: E402
                               plan_random, prepare)
from planning.trajectory import check_safety  # noqa: E402


def row(name, traj, pred, extra=""):
    print(f"| {name:<22} | {traj.length_m:8.1f} | {traj.n_images:6d} | {pred['certainty']:.3f} "
          f"| {pred['certainty_eq7']:.3f} | {extra}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mission", default=str(ROOT / "missions/house.toml"))
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--quick", action="store_true", help="skip the 10x solve and variants")
    args = ap.parse_args()
    m = load_mission(args.mission)

    t0 = time.perf_counter()
    result = make_plan(m, baselines=False)
    wall = time.perf_counter() - t0
    print(f"proxy -> plan.json (global, λ={m.optimization.lambda_}): {wall:.1f} s wall; stages: "
          + ", ".join(f"{k} {v:.2f}" for k, v in result.plan["metrics"]["timings_s"].items()))
    site = result.site

    print("\n| planner                | length m | images | certainty | eq7 | note")
    print("|---|---|---|---|---|---|")
    res = {}
    for lam in (0.1, 0.5, 1.0, 2.0):
        traj = plan_global(site, lam)
        pred, _, _ = evaluate(site, traj)
        res[lam] = (traj, pred)
        row(f"global λ={lam}", traj, pred)
    traj = plan_nbv(site)
    pred, _, _ = evaluate(site, traj)
    res["nbv"] = (traj, pred)
    row("greedy NBV", traj, pred)
    lens, imgs, certs, eq7 = [], [], [], []
    for s in range(args.seeds):
        t = plan_random(site, seed=s)
        p, _, _ = evaluate(site, t)
        lens.append(t.length_m), imgs.append(t.n_images), certs.append(p["certainty"])
        eq7.append(p["certainty_eq7"])
    print(f"| random ({args.seeds} seeds)      | {np.mean(lens):8.1f} | {np.mean(imgs):6.1f} | "
          f"{np.mean(certs):.3f} | {np.mean(eq7):.3f} | certainty sd {np.std(certs):.3f}")
    res["random"] = np.mean(lens), np.mean(certs)
    for name, (r, alt) in {"circle 30 m / r 30 m": (30.0, 30.0),
                           "circle 20 m / r 37 m": (37.0, 20.0)}.items():
        t = plan_circle(site, r, alt)
        p, _, _ = evaluate(site, t)
        try:
            check_safety(m, site.airspace, t)
            note = "safe"
        except Exception as e:  # report, do not emit
            note = f"UNSAFE: {e}"
        row(name, t, p, note)

    # The target read as a budget: the global planner given half of NBV's / random's length
    # (L_eucl), with the small λ that lets it use that budget.
    half = {}
    for name, length in (("nbv", res["nbv"][0].length_m), ("random", res["random"][0])):
        opt = dataclasses.replace(m.optimization, max_length_m=0.5 * length)
        s_half = dataclasses.replace(site, mission=dataclasses.replace(m, optimization=opt))
        t = plan_global(s_half, 0.1)
        p, _, _ = evaluate(s_half, t)
        half[name] = p["certainty"]
        row(f"global λ=0.1, ½ {name} L", t, p, f"L_eucl {0.5 * length:.0f} m")

    g1, g01 = res[1.0], res[0.1]
    nbv = res["nbv"]
    print(f"\nλ=1 vs λ=0.1: certainty {100 * (g1[1]['certainty'] / g01[1]['certainty'] - 1):+.1f} %"
          f", length ×{g1[0].length_m / g01[0].length_m:.2f}  (targets: ≥ −5 %, ≤ ×0.55)")
    print(f"global λ=1 vs NBV: certainty {g1[1]['certainty']:.3f} vs {nbv[1]['certainty']:.3f}, "
          f"length ×{g1[0].length_m / nbv[0].length_m:.2f}; vs random: {res['random'][1]:.3f}, "
          f"×{g1[0].length_m / res['random'][0]:.2f}  (target: ≥ certainty at ≤ ×0.5)")
    print(f"global with half their length as L_eucl (λ=0.1): {half['nbv']:.3f} vs NBV "
          f"{nbv[1]['certainty']:.3f}, {half['random']:.3f} vs random {res['random'][1]:.3f}")

    if not args.quick:
        from planning.orienteering import metric_closure, objective, reward_nodes, solve
        nodes = reward_nodes(site.graph, site.greedy.reward)
        cl = metric_closure(site.graph, nodes)
        rw = np.concatenate([[0.0], site.greedy.reward[nodes[1:]]])
        tl = m.optimization.time_limit_s
        lim = site.airspace.restricted_limits_m
        t0 = time.perf_counter()
        a = solve(cl, rw, 1.0, m.optimization.max_length_m, lim, tl)
        t1 = time.perf_counter()
        b = solve(cl, rw, 1.0, m.optimization.max_length_m, lim, 10 * tl, effort=10.0)
        t2 = time.perf_counter()
        print(f"\nsolver (additive rewards, λ=1): objective {objective(a, 1.0):.1f} at effort 1 "
              f"({t1 - t0:.1f} s) vs {objective(b, 1.0):.1f} at effort 10 ({t2 - t1:.1f} s): "
              f"{100 * (objective(a, 1.0) / objective(b, 1.0) - 1):+.2f} % (target within 1 %)")

        print("\n| variant | nodes | restricted nodes | edges | restricted edges | length m | "
              "images | certainty |")
        print("|---|---|---|---|---|---|---|---|")
        for v in ("house", "house_b", "house_bs", "house_bcs"):
            mv = load_mission(ROOT / f"missions/{v}.toml")
            r = make_plan(mv, baselines=False)
            g = r.plan["metrics"]["graph"]
            mt = r.plan["metrics"]
            print(f"| {v} | {g['nodes']} | {g['restricted_nodes']} | {g['edges']} | "
                  f"{g['restricted_edges']} | {mt['path_length_m']:.0f} | {mt['images']} | "
                  f"{mt['predicted']['certainty']:.3f} |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak memory {peak:.0f} MB")


if __name__ == "__main__":
    main()
