#!/usr/bin/env python3
"""Planner benchmark on the embedded House (paper §4.1.1–4.1.2, Fig. 7, Table 2).

Prints path length, images, certainty R(T)/J and stage timings for λ ∈ {0.1, 0.5, 1, 2} and
the baselines (random over N seeds, NBV, orbits), node/edge counts for NS / B / BS / BCS, the
solver against a 10× longer search (effort 10), and peak memory. Figures, not a test:

    .venv/bin/python tools/bench_plan.py [--mission missions/house.toml] [--seeds 50]

``--curves SITE ...``: global (the frontier of budget-driven plans and λ plans) against
next-best-view at every length, side by side, and the worst ratio. A SITE is a mission TOML or
``scene:seed:grid_m[:surface_spacing_m]`` (scenes built on the fly by tools/bench_sites.py,
e.g. ``farm:0:2``, the long farm building, or ``block_140:0:2:1.2``, a 140 m city block) or
``MISSION.toml@grid_m`` (that mission with its viewpoint grid at grid_m, e.g.
``missions/delft.toml@2``). NBV's curve is taken two ways: its prefixes as flown (no way home) and
closed (each prefix plus the way home, a plan that could be flown). ``--refine N``: N rounds
of budgets added at the closed NBV prefixes where the frontier is behind (see :func:`curves`).
``--ablation SITE ...``: each solver stage switched off in turn (objective F, certainty, time).
``--scale SITE ...``: each site planned (λ plan) in a fresh process: viewpoints (candidates),
surface points, visibility pairs, wall time per stage, CPU time (all threads) and peak memory,
and the growth of time and memory against candidates × surface points between consecutive
sites.
``--restricted-audit``: metres above restricted labels on the cases of
tests/planning/plan/test_restricted_length.py, as the planner reports them, as a downward ray cast on the TRUE
scene counts them (simworld/path_truth.py) and by the old rule (2D track over the raw label).
``--summary MISSION ...``: ``gcs plan``'s figures per mission (plan, baselines, stage timings,
peak memory; a missing proxy is built from ``[scene.import]`` first, as ``gcs plan`` does).
``--time-limit S`` raises the tour search's time cap for every run, so that work limits, not
the clock, end each search on a loaded machine; any row whose search still stopped at its cap
says ``TIME CAP HIT`` (its plan may differ between runs).
Every run prints the git commit.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planning.config import load_mission  # noqa: E402
from planning.pipeline import (evaluate, make_plan, nbv_prefixes, plan_circle,  # noqa: E402
                               plan_frontier, plan_global, plan_nbv, plan_random, prepare)
from planning.plan.trajectory import check_safety  # noqa: E402


def row(name, traj, pred, extra=""):
    print(f"| {name:<22} | {traj.length_m:8.1f} | {traj.n_images:6d} | {pred['certainty']:.3f} "
          f"| {pred['certainty_eq7']:.3f} | {' '.join(x for x in (extra, cap_note()) if x)}")


class _CapWatch(logging.Handler):
    """Counts the planner's "reached its time cap" warnings: a search cut by its cap may give
    another plan on another run or machine, so every figure it touched says so."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.hits: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        if "time cap" in record.getMessage():
            self.hits.append(record.name.rsplit(".", 1)[-1])


_CAPS = _CapWatch()
logging.getLogger("planning").addHandler(_CAPS)


def cap_note() -> str:
    """"TIME CAP HIT (...)" when a search stopped at its time cap since the last call, else ""."""
    hits, _CAPS.hits[:] = list(_CAPS.hits), []
    return f"TIME CAP HIT ({', '.join(sorted(set(hits)))})" if hits else ""


def mission_for_bench(path, time_limit_s: float | None):
    """The mission at ``path``, its tour-search cap raised to ``time_limit_s`` when given (so
    work limits, not the clock, end the search on a loaded machine: deterministic plans)."""
    m = load_mission(path)
    return m.with_overrides(time_limit_s=time_limit_s) if time_limit_s else m


def load_site(spec: str, time_limit_s: float | None = None):
    """A prepared Site from a mission path or ``scene:seed:grid_m``, and its prepare time;
    ``time_limit_s`` overrides the search's time cap (so work limits bind on a loaded box)."""
    sys.path.insert(0, str(ROOT / "tools"))
    from bench_sites import grid_variant, site_mission
    if spec.endswith(".toml"):
        path = Path(spec)
    elif ".toml@" in spec:
        base, grid = spec.rsplit("@", 1)
        path = grid_variant(Path(base), float(grid))
    else:
        scene, seed, grid, *spacing = spec.split(":")
        path = site_mission(scene, int(seed), float(grid),
                            surface_spacing_m=float(spacing[0]) if spacing else None)
    t0 = time.perf_counter()
    m = load_mission(path)
    if time_limit_s:
        m = m.with_overrides(time_limit_s=time_limit_s)
    site = prepare(m)
    return site, time.perf_counter() - t0


def at_length(lengths, certs, ell):
    """The best certainty among points no longer than ``ell`` (0 if none)."""
    ok = np.asarray(lengths) <= ell + 1e-6
    return float(np.max(np.asarray(certs)[ok])) if ok.any() else 0.0


def _shortfalls(ls, cs, ell, certs, lo):
    """Per NBV prefix of length ≥ ``lo``: the ratio (best global plan no longer) / NBV, and
    the prefixes' lengths; plans are (lengths ``ls``, certainties ``cs``)."""
    ok = np.asarray(ell) >= lo
    r = np.array([at_length(ls, cs, x) / max(y, 1e-9) for x, y in zip(ell[ok], certs[ok])])
    return r, np.asarray(ell)[ok]


def curves(spec: str, lambdas=(1.0, 0.5, 0.1), step_m: float = 25.0,
           time_limit_s: float | None = None, refine: int = 0) -> float:
    """Global against NBV on one site; returns the worst ratio over NBV's closed prefixes.

    ``refine`` rounds: a uniform ladder is a step function of length, and NBV's curve rises
    between two budgets, so a prefix just short of a budget is compared with the plan of the
    budget below (the worst ratios sit there). Each round plans a frontier at the lengths of
    the (at most 8) closed NBV prefixes where the best global plan no longer than them is
    behind, worst first; the plans of all rounds together are the frontier the ratio is
    taken over. With enough rounds the strict claim reads: for every flyable NBV prefix
    there is a global plan no longer with at least its certainty."""
    site, t_prep = load_site(spec, time_limit_s)
    n_rw = int((site.greedy.reward > 1e-3).sum())
    from planning.tolerances import MAX_REWARD_NODES
    print(f"\n## {spec}: {len(site.viewpoints.positions_enu)} viewpoints, {n_rw} with reward "
          f"(cap {MAX_REWARD_NODES}), {site.views.n_points} surface points, "
          f"L_eucl {site.mission.optimization.max_length_m:.0f} m; prepare {t_prep:.0f} s")
    flown, closed, nbv_c = nbv_prefixes(site)
    t0 = time.perf_counter()
    L = site.mission.optimization.max_length_m
    budgets = tuple(np.arange(step_m, L + 1e-6, step_m))
    front = [(b, tr, evaluate(site, tr)[0]["certainty"])
             for b, tr in plan_frontier(site, budgets)]
    t_front = time.perf_counter() - t0
    pts = [(tr.length_m, c) for _, tr, c in front]
    print(f"frontier: {len(front)} budgets in {t_front:.0f} s")
    print("| budget m | global length m | images | global certainty | NBV closed | NBV flown "
          "| ratio closed | ratio flown |")
    print("|---|---|---|---|---|---|---|---|")
    for b, tr, c in front:
        nc, nf = at_length(closed, nbv_c, tr.length_m), at_length(flown, nbv_c, tr.length_m)
        print(f"| {b:.0f} | {tr.length_m:.0f} | {tr.n_images} | {c:.3f} | {nc:.3f} | {nf:.3f} "
              f"| {c / max(nc, 1e-9):.3f} | {c / max(nf, 1e-9):.3f} |")
    for lam in lambdas:
        t0 = time.perf_counter()
        tr = plan_global(site, lam)
        c = evaluate(site, tr)[0]["certainty"]
        pts.append((tr.length_m, c))
        nc, nf = at_length(closed, nbv_c, tr.length_m), at_length(flown, nbv_c, tr.length_m)
        print(f"| λ = {lam:g} | {tr.length_m:.0f} | {tr.n_images} | {c:.3f} | {nc:.3f} | "
              f"{nf:.3f} | {c / max(nc, 1e-9):.3f} | {c / max(nf, 1e-9):.3f} | "
              f"{time.perf_counter() - t0:.0f} s")
    # Every length of NBV's curve from the smallest budget on: the best global plan no longer.
    lo = front[0][0] if front else 0.0

    def worst_of(pts):
        ls, cs = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
        out = {}
        for name, ell in (("closed", closed), ("flown", flown)):
            r, at = _shortfalls(ls, cs, ell, nbv_c, lo)
            k = int(np.argmin(r)) if len(r) else 0
            out[name] = ((float(r[k]), float(at[k]), int((r < 1.0).sum()), len(r)) if len(r)
                         else (np.nan, np.nan, 0, 0))
        return out

    def report(tag, w):
        print(f"worst ratio global / NBV over NBV's curve from {lo:.0f} m ({tag}): closed "
              f"{w['closed'][0]:.3f} (at {w['closed'][1]:.0f} m; {w['closed'][2]} of "
              f"{w['closed'][3]} prefixes behind), flown {w['flown'][0]:.3f} (at "
              f"{w['flown'][1]:.0f} m; {w['flown'][2]} of {w['flown'][3]} behind)")

    w = worst_of(pts)
    report(f"ladder of {len(front)}", w)
    n_budgets = len(front)
    planned = [b for b, _, _ in front]        # budgets tried (a refined one is not retried)
    for rnd in range(refine):
        ls, cs = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
        r, at = _shortfalls(ls, cs, closed, nbv_c, lo)
        behind = np.argsort(r, kind="stable")
        new: list[float] = []
        for k in behind:
            if r[k] >= 1.0 or len(new) == 8:
                break
            # The prefix's exact length: a budget rounded down (as before 2026-12-22, to
            # 0.1 m) can leave out the prefix's own stops, and one rounded up would let the
            # plan be longer than the prefix it is compared with.
            b = float(at[k])
            if all(abs(b - x) > 1e-3 for x in new + planned):
                new.append(b)
        if not new:
            break
        planned += new
        t0 = time.perf_counter()
        more = [(b, tr, evaluate(site, tr)[0]["certainty"])
                for b, tr in plan_frontier(site, tuple(sorted(new)))]
        pts += [(tr.length_m, c) for _, tr, c in more]
        n_budgets += len(more)
        print(f"refine {rnd + 1}: budgets " + ", ".join(
            f"{b:.0f} m → {c:.3f}" for b, _, c in more) + f" ({time.perf_counter() - t0:.0f} s)")
        w = worst_of(pts)
        report(f"{n_budgets} budgets after refine {rnd + 1}", w)
    return w["closed"][0]


def ablation(spec: str, lam: float = 1.0, time_limit_s: float | None = None) -> None:
    """Each solver stage off in turn: F(T) (true objective), certainty, length, time."""
    from planning.tour.orienteering import SOLVER_STAGES
    from planning.tolerances import REWARD_PATCH_M2
    site, _ = load_site(spec, time_limit_s)
    patch = site.mission.target.surface_spacing_m ** 2 / REWARD_PATCH_M2
    full = SOLVER_STAGES | {"polish"}
    print(f"\n## ablation {spec}, λ = {lam:g}")
    print("| stages | F | certainty | length m | time s |")
    print("|---|---|---|---|---|")
    variants = [("all", full)] + [(f"no {x}", full - {x}) for x in sorted(full)] + \
        [("insertion only", frozenset())]
    for name, st in variants:
        t0 = time.perf_counter()
        tr = plan_global(site, lam, stages=st)
        dt = time.perf_counter() - t0
        p = evaluate(site, tr)[0]
        print(f"| {name} | {patch * p['R'] - lam * tr.length_m:.1f} | {p['certainty']:.3f} | "
              f"{tr.length_m:.0f} | {dt:.1f} | {cap_note()}")


# --restricted-audit: the cases of tests/planning/plan/test_restricted_length.py. On the random layouts the
# street is wider or lies between home and target: 25 m let the plans cross it (as in the test).
AUDIT_CASES = (("house", 0, "missions/house_bs.toml", None),
               ("lshape", 0, "missions/lshape.toml", None),
               *(("random", s, "missions/house_bs.toml", 25.0) for s in (3, 6, 16)))


def audit_mission(scene: str, seed: int, base: str, street_m: float | None) -> Path:
    """The mission of one audit case, as tests/planning/plan/test_restricted_length.py builds it: ``base``
    itself for the embedded scenes; for a random layout its scene files and a mission extending
    ``base`` (tests/conftest.write_mission, which also picks the take-off spot) with the street
    limit ``street_m`` and the target seed on the roof below the layout's seed."""
    if seed == 0:
        return ROOT / base
    import open3d as o3d
    sys.path[:0] = [str(ROOT / "tools"), str(ROOT / "tests")]
    from bench_sites import CACHE
    from conftest import write_mission
    from simworld.synthetic import build_scene
    s = build_scene(scene, seed)
    x, y = (float(c) for c in s.target_seed_enu[:2])      # a gable roof rises above the seed
    ray = o3d.core.Tensor(np.array([[x, y, 60.0, 0, 0, -1]], np.float32))
    z = 60.0 - float(s.raycasting_scene().cast_rays(ray)["t_hit"].numpy()[0])
    extra = (f"\n[target]\nseed_enu_m = {[round(x, 2), round(y, 2), round(z, 2)]}\n"
             f'[airspace]\nprohibited = ["building"]\nrestricted = {{ street = {street_m} }}\n')
    return write_mission(CACHE / f"audit_{scene}{seed}", scene, seed, base=Path(base).stem,
                         extra=extra)


def restricted_audit(time_limit_s: float | None) -> None:
    """Metres above each restricted label per plan: as the planner reports them, as the
    independent ray cast on the TRUE scene counts them (simworld.path_truth), and by the old
    rule (horizontal ground track over the label's own cells: no climbs, no margin), so the
    under-count that rule had can be re-measured on today's plans."""
    from planning import labels as L
    from planning.plan.trajectory import restricted_lengths
    from simworld.path_truth import true_label_metres
    from simworld.synthetic import SyntheticScene
    print("\n## restricted audit: metres above restricted labels, reported vs true")
    print("| case | label | limit m | reported m | true (ray-cast) m | true − reported m | "
          "old rule (2D, raw label) m | grid m | true ≤ reported + grid | note |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for scene, seed, base, street_m in AUDIT_CASES:
        m = mission_for_bench(audit_mission(scene, seed, base, street_m), time_limit_s)
        result = make_plan(m, baselines=False)
        site, traj = result.site, result.trajectory
        note = cap_note()
        labels = site.airspace.restricted_labels
        gt = SyntheticScene.from_ply(m.scene.ground_truth)
        reported = restricted_lengths(site.airspace, traj, labels)
        true = true_label_metres(traj.positions, gt, labels)
        f = site.airspace.field
        flat = traj.positions.copy()
        flat[:, 2] = 0.0
        old = f.mask_lengths(flat[:-1], flat[1:], [f.over(lab) for lab in labels]).sum(axis=0)
        grid = m.viewpoints.grid_spacing_m
        for lab, lim, r, t, o in zip(labels, site.airspace.restricted_limits_m, reported, true,
                                     old):
            name = L.name_of(lab)
            assert abs(result.plan["metrics"]["restricted_length_m"][name] - r) < 0.01
            print(f"| {scene} {seed} ({Path(base).stem}) | {name} | {lim:g} | {r:.1f} | "
                  f"{t:.1f} | {t - r:+.1f} | {o:.1f} | {grid:g} | "
                  f"{'yes' if t <= r + grid else 'NO'} | {note} |")


def plan_summary(path: str, time_limit_s: float | None) -> None:
    """``gcs plan``'s run on one mission, with its baselines: the figures of its plan.json
    (length, images, certainty, restricted metres, baselines, stage timings), wall time and
    this process's peak memory. Run it alone in its process for a site's memory figure."""
    m = mission_for_bench(path, time_limit_s)
    if not m.scene.proxy.exists() and m.scene.proxy_import is not None:
        from gcs.workflow import proxy_from_import    # what `gcs plan` does on a first run
        t0 = time.perf_counter()
        proxy_from_import(m)
        print(f"\n{path}: proxy built from [scene.import] in {time.perf_counter() - t0:.0f} s")
    t0 = time.perf_counter()
    r = make_plan(m, baselines=True)
    wall = time.perf_counter() - t0
    mt = r.plan["metrics"]
    pr = mt["predicted"]
    print(f"\n## {path}: proxy -> plan.json {wall:.1f} s wall (baselines included), peak memory "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB {cap_note()}")
    print("stages s: " + ", ".join(f"{k} {v:.1f}" for k, v in mt["timings_s"].items()))
    print(f"graph: {mt['graph']}; surface points {pr['surface_points']}")
    print(f"plan: {mt['path_length_m']:.0f} m, {mt['images']} images, certainty "
          f"{pr['certainty']:.3f} (Eq. 7 {pr['certainty_eq7']:.3f}), seen "
          f"{pr['fraction_seen']:.2f}, from >= 3 segments {pr['fraction_segments_ge_3']:.2f}, "
          f"prohibited viewpoints {mt['prohibited_viewpoints']}, flight time "
          f"{mt['flight_time_s']:.0f} s")
    from planning import labels as L
    air = r.site.airspace
    limit = {L.name_of(lab): lim for lab, lim in zip(air.restricted_labels,
                                                     air.restricted_limits_m)}
    print("restricted m: " + (", ".join(f"{k} {v:.1f} (limit {limit[k]:g})" for k, v in
                                        mt["restricted_length_m"].items()) or "none"))
    print("baselines: " + "; ".join(
        f"{k} {b['path_length_m']:.0f} m / {b['images']} images / {b['certainty']:.3f}"
        f"{'' if b['safe'] else ' (unsafe)'}" for k, b in mt["baselines"].items()))


def scale_one(spec: str) -> dict:
    """Plan one site from scratch in this process; figures as a dict (one JSON line)."""
    # CPU seconds (all threads of this process) beside wall seconds: on a shared machine the
    # wall time grows with the other jobs' load, the CPU time much less.
    t0, c0 = time.perf_counter(), time.process_time()
    site, _ = load_site(spec)
    c_prep = time.process_time() - c0
    traj = plan_global(site)
    t_plan, c_plan = time.perf_counter() - t0, time.process_time() - c0
    t1 = time.perf_counter()
    plan_frontier(site)
    t_front = time.perf_counter() - t1
    return {"site": spec, "candidates": len(site.viewpoints.positions_enu),
            "surface_points": site.views.n_points, "pairs": int(len(site.views.vp)),
            "reward_nodes": int((site.greedy.reward > 1e-3).sum()),
            "wall_s": round(t_plan, 1), "cpu_s": round(c_plan, 1),
            "cpu_prepare_s": round(c_prep, 1), "frontier_s": round(t_front, 1),
            "stages_s": {k: round(v, 1) for k, v in site.timings.items()},
            "peak_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
            "length_m": round(traj.length_m)}


def scale(specs) -> None:
    import json
    rows = []
    print("| site | candidates | surface points | pairs | reward nodes | proxy → λ plan s | "
          "CPU s (prepare) | frontier s | peak MB | stages s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for spec in specs:
        out = subprocess.run([sys.executable, __file__, "--scale-one", spec], cwd=ROOT,
                             capture_output=True, text=True)
        line = [x for x in out.stdout.splitlines() if x.startswith("{")]
        if not line:
            print(f"| {spec} | failed: {out.stderr.strip().splitlines()[-1:]} |")
            continue
        r = json.loads(line[-1])
        rows.append(r)
        print(f"| {spec} | {r['candidates']} | {r['surface_points']} | {r['pairs']} | "
              f"{r['reward_nodes']} | {r['wall_s']} | {r['cpu_s']} ({r['cpu_prepare_s']}) | "
              f"{r['frontier_s']} | {r['peak_mb']} | "
              + ", ".join(f"{k} {v}" for k, v in r["stages_s"].items()) + " |")
    for a, b in zip(rows[:-1], rows[1:]):
        size = (b["candidates"] * b["surface_points"]) / (a["candidates"] * a["surface_points"])
        print(f"{a['site']} → {b['site']}: candidates × points ×{size:.2f}, time "
              f"×{b['wall_s'] / a['wall_s']:.2f} (CPU ×{b['cpu_s'] / a['cpu_s']:.2f}), memory "
              f"×{b['peak_mb'] / a['peak_mb']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mission", default=str(ROOT / "missions/house.toml"))
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--quick", action="store_true", help="skip the 10x solve and variants")
    ap.add_argument("--curves", nargs="+", metavar="SITE", help="global vs NBV at every length")
    ap.add_argument("--ablation", nargs="+", metavar="SITE", help="solver stages switched off")
    ap.add_argument("--scale", nargs="+", metavar="SITE", help="time and memory vs size")
    ap.add_argument("--scale-one", metavar="SITE", help=argparse.SUPPRESS)
    ap.add_argument("--summary", nargs="+", metavar="MISSION",
                    help="gcs plan's figures (plan, baselines, timings, memory) per mission")
    ap.add_argument("--restricted-audit", action="store_true",
                    help="metres above restricted labels: reported vs ray-cast on the truth")
    ap.add_argument("--step", type=float, default=25.0, help="--curves: budget ladder step, m")
    ap.add_argument("--refine", type=int, default=0,
                    help="--curves: rounds of budgets added where NBV's closed curve is ahead")
    ap.add_argument("--time-limit", type=float, default=None,
                    help="override optimization.time_limit_s (every run)")
    args = ap.parse_args()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    if args.scale_one:
        import json
        print(json.dumps(scale_one(args.scale_one)))
        return
    print(f"commit {commit}")
    if args.scale:
        scale(args.scale)
        return
    if args.restricted_audit:
        restricted_audit(args.time_limit)
        return
    if args.summary:
        for path in args.summary:
            plan_summary(path, args.time_limit)
        return
    if args.curves or args.ablation:
        worst = [curves(s, step_m=args.step, time_limit_s=args.time_limit, refine=args.refine)
                 for s in args.curves or ()]
        if worst:
            print(f"\nworst ratio over all sites (closed NBV prefixes): {min(worst):.3f}")
        for s in args.ablation or ():
            ablation(s, time_limit_s=args.time_limit)
        return
    m = mission_for_bench(args.mission, args.time_limit)
    print(f"mission {args.mission}, tour-search time cap {m.optimization.time_limit_s:g} s; "
          "a search cut by its cap is marked TIME CAP HIT")

    t0 = time.perf_counter()
    result = make_plan(m, baselines=False)
    wall = time.perf_counter() - t0
    print(f"proxy -> plan.json (global, λ={m.optimization.lambda_}): {wall:.1f} s wall; stages: "
          + ", ".join(f"{k} {v:.2f}" for k, v in result.plan["metrics"]["timings_s"].items())
          + f" {cap_note()}")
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
    print(f"\nλ=1 vs λ=0.1: certainty {100 * (g1[1]['certainty'] / g01[1]['certainty'] - 1):+.2f} %"
          f", length ×{g1[0].length_m / g01[0].length_m:.2f}  (targets: ≥ −5 %, ≤ ×0.55)")
    print(f"global λ=1 vs NBV: certainty {g1[1]['certainty']:.3f} vs {nbv[1]['certainty']:.3f}, "
          f"length ×{g1[0].length_m / nbv[0].length_m:.2f}; vs random: {res['random'][1]:.3f}, "
          f"×{g1[0].length_m / res['random'][0]:.2f}  (target: ≥ certainty at ≤ ×0.5)")
    print(f"global with half their length as L_eucl (λ=0.1): {half['nbv']:.3f} vs NBV "
          f"{nbv[1]['certainty']:.3f}, {half['random']:.3f} vs random {res['random'][1]:.3f}")

    if not args.quick:
        from planning.tour.orienteering import metric_closure, objective, reward_nodes, solve
        nodes = reward_nodes(site.graph, site.greedy.reward)
        cl = metric_closure(site.graph, nodes)
        rw = np.concatenate([[0.0], site.greedy.reward[nodes[1:]]])
        tl = m.optimization.time_limit_s
        lim = site.airspace.restricted_limits_m
        t0 = time.perf_counter()
        a = solve(cl, rw, 1.0, m.optimization.max_length_m, lim, tl)
        t1 = time.perf_counter()
        cap_a = cap_note()
        b = solve(cl, rw, 1.0, m.optimization.max_length_m, lim, 10 * tl, effort=10.0)
        t2 = time.perf_counter()
        cap_b = cap_note()
        print(f"\nsolver (additive rewards, λ=1): objective {objective(a, 1.0):.1f} at effort 1 "
              f"({t1 - t0:.1f} s) vs {objective(b, 1.0):.1f} at effort 10 ({t2 - t1:.1f} s): "
              f"{100 * (objective(a, 1.0) / objective(b, 1.0) - 1):+.2f} % (target within 1 %)"
              + (f" effort 1: {cap_a}" if cap_a else "") + (f" effort 10: {cap_b}" if cap_b else ""))

        print("\n| variant | nodes | restricted nodes | edges | restricted edges | length m | "
              "images | certainty | note |")
        print("|---|---|---|---|---|---|---|---|---|")
        for v in ("house", "house_b", "house_bs", "house_bcs"):
            mv = mission_for_bench(ROOT / f"missions/{v}.toml", args.time_limit)
            r = make_plan(mv, baselines=False)
            g = r.plan["metrics"]["graph"]
            mt = r.plan["metrics"]
            print(f"| {v} | {g['nodes']} | {g['restricted_nodes']} | {g['edges']} | "
                  f"{g['restricted_edges']} | {mt['path_length_m']:.0f} | {mt['images']} | "
                  f"{mt['predicted']['certainty']:.3f} | {cap_note()} |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak memory {peak:.0f} MB")


if __name__ == "__main__":
    main()
