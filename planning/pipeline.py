"""From a mission file to plan.json: the stages in order, one line per arrow.

    proxy → target (extract, complete) → airspace (2.5D occupancy, buffers, restrictions)
      → viewpoints (grid) → views (visibility U, look-at, frustum, heuristics)
      → camera graph → additive rewards (greedy) → tour (orienteering | baseline)
      → trajectory → connectivity (capture overlap graph, transit photos)
      → safety check → quality → plan.json + plan_data.npz
    (--frontier: the same site → budget-driven tours at a ladder of lengths → one checked
     plan per budget, :func:`frontier_results`)

Each stage is a pure function of the previous ones; :class:`Site` keeps their results so the
baselines and the benchmark reuse one preparation.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import shapely
from shapely.geometry import MultiPoint

from . import labels as L
from . import plan_file
from .airspace.home import check_home
from .airspace.model import Airspace, build_airspace
from .config import Mission
from .errors import InfeasiblePlan, InputError
from .geodesy import LocalFrame
from .plan.connectivity import connect_trajectory
from .plan.flight_time import flight_time_s as _flight_time
from .plan.holes import find_holes, taken_coverage
from .plan.quality import assess, certainty_curve
from .plan.trajectory import (Trajectory, check_safety, from_poses, restricted_lengths,
                              waypoints_from_vertices)
from .plan_file import GraphMetrics, PlanMetrics, Safety
from .proxy.model import ProxyModel
from .semantics.target import Target, extract_target
from .tolerances import RESTRICTED_MARGIN_M, REWARD_PATCH_M2
from .tour.baselines import nbv_walk, orbit_poses, random_walk, way_home_m
from .tour.graph import CameraGraph, build_graph
from .tour.orienteering import (SOLVER_STAGES, budget_tours, expand, metric_closure,
                                near_home_nodes, reward_nodes, solve)
from .tour.polish import StopGains, TourObjective, polish_tour
from .tour.rewards import Coverage, GreedyResult, greedy_rewards
from .viewpoints.sampling import Viewpoints, sample_viewpoints
from .viewpoints.visibility import Views, compute_views, make_occluder, views_for_poses

log = logging.getLogger(__name__)

PLANNERS = ("global", "nbv", "random", "circle")
Progress = Callable[[str], None]


@dataclass
class Site:
    """One site prepared for planning (:func:`prepare`): the mission, its frame and proxy, the
    target, the airspace, the viewpoints, the occluder, the views, the camera graph and the
    greedy rewards; ``timings`` stage -> s. The planners, the baselines and the frontier of
    one site share it."""

    mission: Mission
    frame: LocalFrame
    proxy: ProxyModel
    target: Target
    airspace: Airspace
    viewpoints: Viewpoints
    occluder: object
    views: Views
    graph: CameraGraph
    greedy: GreedyResult
    timings: dict = field(default_factory=dict)
    # Results that depend on the site alone, computed once (next-best-view's walk: the NBV
    # baseline and the frontier's third start are the same walk).
    memo: dict = field(default_factory=dict, repr=False)


class _Timer:
    def __init__(self, timings: dict, progress: Progress | None):
        self.timings, self.progress = timings, progress

    def __call__(self, stage: str):
        timer = self

        class _Ctx:
            def __enter__(self):
                if timer.progress:
                    timer.progress(stage)
                self.t = time.perf_counter()

            def __exit__(self, *exc):
                timer.timings[stage] = timer.timings.get(stage, 0.0) + time.perf_counter() - self.t
        return _Ctx()


def prepare(mission: Mission, progress: Progress | None = None,
            proxy: ProxyModel | None = None, surface_mask: np.ndarray | None = None) -> Site:
    """The stages before the tour (load → rewards), each timed into ``Site.timings`` and
    announced to ``progress``; ``proxy`` is used instead of reading ``scene.proxy``.
    ``surface_mask`` ((J,) bool over the extracted target's surface points) keeps only those
    points to be seen: a follow-up flight's holes (:func:`plan_followup`); the airspace is the
    whole target's all the same. InfeasiblePlan when no viewpoint is left in free airspace or
    no two neighbours overlap enough; InputError from the target, the airspace or a mask
    of another target."""
    timings: dict = {}
    stage = _Timer(timings, progress)
    with stage("load"):
        frame = mission.frame
        proxy = proxy if proxy is not None else ProxyModel.from_ply(mission.scene.proxy)
    with stage("target"):
        target = extract_target(proxy, mission.target.seed_enu_m,
                                surface_spacing_m=mission.target.surface_spacing_m,
                                seed_radius_m=mission.target.seed_radius_m,
                                source=str(mission.scene.proxy))
    with stage("airspace"):
        airspace = build_airspace(mission, proxy, target)
        check_home(mission, airspace)
    if surface_mask is not None:
        target = _surface_subset(target, surface_mask)
    with stage("viewpoints"):
        vps = sample_viewpoints(mission, airspace)
        if len(vps.positions_enu) == 0:
            raise InfeasiblePlan("no viewpoint is left in free, allowed airspace: relax the "
                                 "buffers, the prohibited labels or the altitude limits")
    with stage("visibility"):
        occluder = make_occluder(*airspace.field.skyline_mesh())
        req = mission.requirements
        views = compute_views(vps.positions_enu, target.points, target.normals, occluder,
                              mission.camera, mission.d_max_m, req.alpha_min_deg,
                              req.alpha_max_deg, mission.viewpoints.look_at_k)
    with stage("graph"):
        graph = build_graph(vps, views, airspace, req.min_overlap,
                            np.asarray(mission.vehicle.home_enu_m, float))
        if graph.n_view_edges == 0:
            raise InfeasiblePlan(f"no two neighbouring viewpoints overlap by "
                                 f"{req.min_overlap:.0%}: lower requirements.min_overlap or the "
                                 "grid spacing")
    with stage("rewards"):
        greedy = greedy_rewards(views, req.views_per_point)
    return Site(mission, frame, proxy, target, airspace, vps, occluder, views, graph, greedy,
                timings)


def _surface_subset(target: Target, mask: np.ndarray) -> Target:
    """``target`` with only the surface points where ``mask``; InputError naming both sizes
    when the mask was made on another target, or when it keeps nothing."""
    mask = np.asarray(mask, bool).reshape(-1)
    if len(mask) != len(target.points):
        raise InputError(f"the holes were measured on a target of {len(mask)} surface points; "
                         f"this mission's target has {len(target.points)} (another mission, "
                         "proxy or target seed than the flight's)", key="holes")
    if not mask.any():
        raise InputError("no surface point left to plan for (no holes)", key="holes")
    return replace(target, points=target.points[mask], normals=target.normals[mask],
                   completed=target.completed[mask])


# ---------------------------------------------------------------------------------------------
# Planners: each returns a Trajectory.

def _global_problem(site: Site, lambda_: float, extra_nodes: np.ndarray | None = None,
                    nodes: np.ndarray | None = None):
    """Closure over the reward nodes (``nodes``, :func:`reward_nodes` unless given) and
    ``extra_nodes`` (graph vertices), their additive rewards (× patch), the true objective
    F(T) of Eq. 8 at ``lambda_`` and a factory of true marginal gains."""
    m = site.mission
    if nodes is None:
        nodes = reward_nodes(site.graph, site.greedy.reward)
    if extra_nodes is not None and len(extra_nodes):
        extra = np.asarray(extra_nodes, np.int64)
        nodes = np.concatenate([nodes[:1], np.union1d(nodes[1:], extra[extra != nodes[0]])])
    if len(nodes) < 2:
        raise InfeasiblePlan("no rewarding viewpoint is connected to home: check the home "
                             "position and the restrictions around it")
    closure = metric_closure(site.graph, nodes)
    patch = m.target.surface_spacing_m ** 2 / REWARD_PATCH_M2
    reward = np.concatenate([[0.0], site.greedy.reward[nodes[1:]]]) * patch
    _explain_unreachable(site, closure, reward)
    true_f = TourObjective(closure, site.views, m.requirements.views_per_point, patch, lambda_,
                           site.graph.home)
    gains = StopGains(closure, site.views, m.requirements.views_per_point, patch)
    return closure, reward, true_f, gains


def plan_global(site: Site, lambda_: float | None = None,
                stages: frozenset[str] = SOLVER_STAGES | {"polish"}) -> Trajectory:
    """The global plan at ``lambda_``; ``stages`` (solver stages and "polish") switches stages
    off for measurement only (tools/bench_plan.py --ablation)."""
    m = site.mission
    lam = m.optimization.lambda_ if lambda_ is None else lambda_
    closure, reward, true_f, _ = _global_problem(site, lam)
    opt = m.optimization
    t0 = time.perf_counter()
    # Search with the additive rewards, but accept and finish on the true objective F(T) of
    # Eq. 8 over every view the tour takes (planning.tour.polish): the additive rewards are exact
    # only along the greedy order.
    tour = solve(closure, reward, lam, opt.max_length_m, site.airspace.restricted_limits_m,
                 0.7 * opt.time_limit_s, opt.seed, score=true_f,
                 stages=frozenset(stages) & SOLVER_STAGES)
    if len(tour.order) <= 2:
        raise InfeasiblePlan("the optimiser found no tour whose reward outweighs its length: "
                             "lower optimization.lambda or relax the limits")
    left = opt.time_limit_s - (time.perf_counter() - t0)   # ~30 % unless the search overran
    order = (polish_tour(tour.order, true_f, opt.max_length_m,
                         site.airspace.restricted_limits_m, time_limit_s=left)
             if "polish" in stages else tour.order)
    return _walk_to_trajectory(site, expand(closure, order))


# Short budgets (below this fraction of L_eucl) can only take what lies near home: the frontier
# adds up to NEAR_HOME_NODES viewpoints they can reach, ranked by their own gain per metre of
# the round trip (planning.tour.orienteering.near_home_nodes), to the largest rewards. Chosen by
# one-off runs of plan_frontier on Delft at 2 m, budgets 53-200 m (not a benchmark option):
# 300 nodes lifted the 59 m plan from 0.006 to 0.012 certainty (NBV's flyable prefix 0.014),
# 800 to 0.017, for 16 s of frontier instead of 13 s; House plans the same or better. The
# benchmark's figures with the NBV seed as well: README, `tools/bench_plan.py --curves`.
NEAR_HOME_BUDGET_FRACTION = 0.25
NEAR_HOME_NODES = 800
# At most this many of next-best-view's first stops join the frontier's closure as its third
# start (budget_tours' seed): the closure's predecessor table holds 4 bytes per node and graph
# vertex (a city block: 133 k vertices, so 700 + 800 + 700 nodes take 1.2 GB).
FRONTIER_SEED_STOPS = 700

# Length budgets of the frontier, as fractions of L_eucl.
FRONTIER_FRACTIONS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


def plan_frontier(site: Site, budgets_m: tuple[float, ...] | None = None
                  ) -> list[tuple[float, Trajectory]]:
    """Certainty-vs-length frontier: one budget-driven plan per length budget (default:
    :data:`FRONTIER_FRACTIONS` of L_eucl), by :func:`planning.tour.orienteering.budget_tours` on the
    true objective. Returns (budget m, trajectory) for every budget a tour fits in; a plan
    is never longer than its budget."""
    m = site.mission
    L = m.optimization.max_length_m
    budgets = tuple(sorted(budgets_m)) if budgets_m else tuple(f * L for f in FRONTIER_FRACTIONS)
    # λ tiny: F ranks by f, and between equal f the shorter tour.
    short = [b for b in budgets if b < NEAR_HOME_BUDGET_FRACTION * L]
    base = reward_nodes(site.graph, site.greedy.reward)
    near = np.zeros(0, np.int64)
    if short and NEAR_HOME_NODES:
        bounds = Coverage(site.views, m.requirements.views_per_point).upper_bounds()
        near = near_home_nodes(site.graph, bounds, base, NEAR_HOME_NODES, short)
    lim = site.airspace.restricted_limits_m
    # Next-best-view's walk as a third start (budget_tours' ``seed``): its stops join the
    # closure, in the order it visits them (first visits only).
    walk = site_nbv_walk(site)
    stops = list(dict.fromkeys(v for v in walk[1:-1] if v != site.graph.home))
    stops = stops[:FRONTIER_SEED_STOPS]
    closure, _, true_f, gains = _global_problem(
        site, 1e-6, np.union1d(near, np.asarray(stops, np.int64)), nodes=base)
    index = {int(v): i for i, v in enumerate(closure.nodes)}
    orders = budget_tours(closure, gains.fresh, [min(b, L) for b in budgets], lim, true_f,
                          near_home=set(np.flatnonzero(np.isin(closure.nodes, near)).tolist()),
                          near_home_budget_m=max(short, default=0.0),
                          seed=tuple(index[int(v)] for v in stops))
    return [(b, _walk_to_trajectory(site, expand(closure, o)))
            for b, o in zip(budgets, orders) if len(o) > 2]


def _explain_unreachable(site: Site, closure, reward) -> None:
    """Fail early with the binding constraint when no reward node can be visited at all."""
    m = site.mission
    out_back = closure.eucl[0, 1:] + closure.eucl[1:, 0]
    if not np.any(out_back <= m.optimization.max_length_m):
        raise InfeasiblePlan(f"optimization.max_length_m {m.optimization.max_length_m:g} m is "
                             f"below the {out_back.min():.0f} m needed to reach the nearest "
                             "rewarding viewpoint and return")
    for r, (l, lim) in enumerate(zip(site.airspace.restricted_labels,
                                     site.airspace.restricted_limits_m)):
        need = closure.sem[r, 0, 1:] + closure.sem[r, 1:, 0]
        if not np.any(need <= lim + 1e-9):
            f = site.airspace.field
            i, j, _ = f.cell_index(np.asarray(m.vehicle.home_enu_m, float)[None, :2])
            why = (f" (home lies within {RESTRICTED_MARGIN_M:g} m of {L.name_of(l)}: the climb "
                   "and the descent over it count; move vehicle.home_enu_m)"
                   if f.restricted_area(l)[i[0], j[0]] else "")
            raise InfeasiblePlan(f"{L.name_of(l)} limit {lim:g} m is below the {need.min():.0f} m "
                                 f"needed to reach any rewarding viewpoint and return{why}")



def _walk_to_trajectory(site: Site, walk: list[int]) -> Trajectory:
    v = site.views
    return waypoints_from_vertices(walk, site.graph.home, site.viewpoints.positions_enu,
                                   v.yaw_deg, v.pitch_deg,
                                   np.asarray(site.mission.vehicle.home_enu_m, float))


def site_nbv_walk(site: Site) -> list[int]:
    """Next-best-view's walk on the site (deterministic; computed once per site and inputs:
    the entry names them all, so a site copied by ``dataclasses.replace`` with another mission
    or graph, which shares the memo, gets its own walk)."""
    m = site.mission
    args = (site.graph, site.views, m.requirements.views_per_point,
            m.optimization.max_length_m, tuple(site.airspace.restricted_limits_m))
    key = ("nbv_walk", *args[2:])
    hit = site.memo.get(key)
    if hit is None or hit[0] is not site.graph or hit[1] is not site.views:
        hit = site.memo[key] = (site.graph, site.views, nbv_walk(*args))
    return list(hit[2])


def plan_nbv(site: Site) -> Trajectory:
    """The next-best-view baseline's trajectory (:func:`site_nbv_walk`)."""
    return _walk_to_trajectory(site, site_nbv_walk(site))


def nbv_prefixes(site: Site) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Next-best-view's curve, one entry per capture: (path length as flown m, that length plus
    NBV's own way home m, certainty). The second is the length of the plan NBV would fly if
    stopped after that capture (:func:`planning.tour.baselines.way_home_m`: the route its walk
    closes with and budgets by), what a global plan of the same length is compared with."""
    traj = plan_nbv(site)
    _, _, curve = evaluate(site, traj)
    back = way_home_m(site.graph)[traj.viewpoint[np.flatnonzero(traj.capture)]]
    return curve[:, 0], curve[:, 0] + back, curve[:, 1]


def plan_random(site: Site, seed: int | None = None) -> Trajectory:
    """The random baseline's trajectory, with ``seed`` (default ``optimization.seed``)."""
    walk = random_walk(site.graph, site.mission.optimization.max_length_m,
                       site.mission.optimization.seed if seed is None else seed)
    return _walk_to_trajectory(site, walk)


def plan_circle(site: Site, radius_m: float = 30.0, altitude_m: float = 30.0,
                n_images: int = 100) -> Trajectory:
    """The orbit baseline: ``n_images`` photos on a circle of ``radius_m`` at ``altitude_m``
    (ENU z, m) around the centre of the target's box, looking at it, closed over the first
    photo; from home and back."""
    lo, hi = site.target.bbox
    centre = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2])
    pos, yaw, pitch = orbit_poses(centre, radius_m, altitude_m, n_images)
    # Close the orbit: back over the first photo position before descending home.
    pos = np.vstack([pos, pos[:1]])
    yaw, pitch = np.append(yaw, yaw[0]), np.append(pitch, pitch[0])
    cap = np.append(np.ones(n_images, bool), False)
    return from_poses(np.asarray(site.mission.vehicle.home_enu_m, float), pos, yaw, pitch, cap)


# ---------------------------------------------------------------------------------------------
# Evaluation

def trajectory_views(site: Site, traj: Trajectory) -> tuple[Views, np.ndarray]:
    """Views scoring the captures of ``traj`` and the capture indices into them, in order."""
    cap = np.flatnonzero(traj.capture)
    vps = traj.viewpoint[cap]
    if len(cap) and (vps >= 0).all():
        return site.views, vps
    m, req = site.mission, site.mission.requirements
    views = views_for_poses(traj.positions[cap], traj.yaw_deg[cap], traj.pitch_deg[cap],
                            site.target.points, site.target.normals, site.occluder, m.camera,
                            m.d_max_m, req.alpha_min_deg, req.alpha_max_deg)
    return views, np.arange(len(cap))


def evaluate(site: Site, traj: Trajectory) -> tuple[dict, dict, np.ndarray]:
    """The predicted quality of ``traj``'s captures: the summary figures and the per-point
    arrays (:func:`planning.plan.quality.assess`), and the certainty curve ((k, 2): metres
    flown, certainty after each capture)."""
    m = site.mission
    views, sel = trajectory_views(site, traj)
    predicted, per_point = assess(views, sel, m.requirements.views_per_point, m.d_max_m,
                                  m.camera)
    curve = certainty_curve(views, sel, traj.capture_leg_lengths(),
                            m.requirements.views_per_point)
    return predicted, per_point, curve


def flight_time_s(mission: Mission, traj: Trajectory) -> float:
    """Estimated seconds (:mod:`planning.plan.flight_time`): a stop with a hold at every capture,
    at home and at the top of the take-off climb."""
    v = mission.vehicle
    stops = traj.capture.copy()
    stops[[0, 1, -2, -1]] = True
    return _flight_time(traj.positions, stops, v.speed_m_s,
                        hold_s=np.where(traj.capture, v.hold_s, 0.0), captures=traj.n_images)


# ---------------------------------------------------------------------------------------------
# The whole job

@dataclass
class PlanResult:
    """A plan as :func:`make_plan` made it: ``plan`` the plan.json mapping, ``arrays`` those of
    plan_data.npz, the flown ``trajectory`` and the ``site`` it was planned on."""

    plan: dict
    arrays: dict
    trajectory: Trajectory
    site: Site


def make_plan(mission: Mission, planner: str = "global", lambda_: float | None = None,
              baselines: bool = True, random_seeds: int = 5, progress: Progress | None = None,
              site: Site | None = None) -> PlanResult:
    """Plan ``mission`` with ``planner`` (one of :data:`PLANNERS`; ``lambda_``, for the global
    one, overrides ``optimization.lambda``), then connect its captures (transit photos where
    they would not match), check its safety, predict its quality and, with ``baselines``,
    score the baselines (``random_seeds`` random walks averaged). ``site`` reuses a
    preparation (:func:`prepare`). InputError for an unknown planner; InfeasiblePlan, with
    the reason, when no safe plan is found."""
    if planner not in PLANNERS:
        raise InputError(f"unknown planner {planner!r}; allowed: {', '.join(PLANNERS)}",
                         key="--planner")
    site = site or prepare(mission, progress)
    with _Timer(site.timings, progress)("optimization"):
        traj = {"global": lambda: plan_global(site, lambda_), "nbv": lambda: plan_nbv(site),
                "random": lambda: plan_random(site), "circle": lambda: plan_circle(site)}[planner]()
    return _finish_plan(site, traj, planner, lambda_, baselines, random_seeds, progress)


def _finish_plan(site: Site, traj: Trajectory, planner: str, lambda_: float | None,
                 baselines: bool, random_seeds: int, progress: Progress | None,
                 **plan_keys) -> PlanResult:
    """A planned trajectory made a plan: its captures connected (transit photos where they
    would not match), its safety checked (InfeasiblePlan otherwise), its quality predicted,
    with ``baselines`` the baselines scored; ``plan_keys`` go into plan.json as they are."""
    mission = site.mission
    stage = _Timer(site.timings, progress)
    with stage("connectivity"):
        traj, connectivity = connect_trajectory(
            traj, *trajectory_views(site, traj), site.target.points,
            mission.target.surface_spacing_m, mission.vehicle.hold_s,
            certainty=lambda t: evaluate(site, t)[0]["certainty"])
    with stage("safety"):
        restricted = check_safety(mission, site.airspace, traj)
    if site.airspace.survey_note:          # the survey was smaller than what the plan flies near
        log.warning("%s", site.airspace.survey_note)
    with stage("quality"):
        predicted, per_point, curve = evaluate(site, traj)
    curves = {f"curve_{planner}": curve}
    baseline_metrics = {}
    if baselines:
        with stage("baselines"):
            baseline_metrics, more = run_baselines(site, exclude=planner, random_seeds=random_seeds)
            curves.update(more)
    metrics = _plan_metrics(site, traj, restricted, predicted, baseline_metrics,
                            dict(site.timings), connectivity)
    # check_safety above passed (it raises otherwise): the verdict every plan file carries.
    plan = _plan_json(site, traj, planner, lambda_, metrics,
                      Safety(True, (), str(mission.scene.proxy)))
    plan.update(plan_keys)
    arrays = _plan_arrays(site, traj, per_point, curves)
    return PlanResult(plan, arrays, traj, site)


def frontier_results(site: Site, budgets_m: tuple[float, ...] | None = None
                     ) -> list[tuple[float, PlanResult]]:
    """The frontier's plans (:func:`plan_frontier`), each checked for safety and scored like
    any plan: (budget m, result) with ``plan["frontier_budget_m"]`` set."""
    out = []
    for b, traj in plan_frontier(site, budgets_m):
        restricted = check_safety(site.mission, site.airspace, traj)
        predicted, per_point, curve = evaluate(site, traj)
        metrics = _plan_metrics(site, traj, restricted, predicted, {}, {})
        plan = _plan_json(site, traj, "global", None, metrics,
                          Safety(True, (), str(site.mission.scene.proxy)), frontier_budget_m=b)
        out.append((b, PlanResult(plan, _plan_arrays(site, traj, per_point,
                                                     {"curve_global": curve}), traj, site)))
    return out


def followup_mission(mission: Mission, used_restricted_m: Mapping[int, float]) -> Mission:
    """The mission of a follow-up sortie: each restricted label's limit (L_sem) less the
    metres the flights before it already flew over that label (at least 0: a limit used up
    is a label the follow-up may not cross at all). The limit is the site's, not the
    sortie's: an operator who agreed to 15 m over the street has 15 m for the whole job."""
    a = mission.airspace
    left = {lab: max(0.0, lim - float(used_restricted_m.get(lab, 0.0)))
            for lab, lim in a.restricted.items()}
    return replace(mission, airspace=replace(a, restricted=left))


@dataclass
class FollowupResult:
    """A follow-up plan (:func:`plan_followup`): ``result`` the plan over the holes (None
    when no safe viewpoint can close any of them), and the holes no set of candidate
    viewpoints in free, allowed airspace closes (``unreachable`` (J,) bool over the mission's
    target points)."""

    result: PlanResult | None
    unreachable: np.ndarray


def plan_followup(mission: Mission, holes: np.ndarray, used_restricted_m: Mapping[int, float],
                  budget_m: float | None = None, progress: Progress | None = None,
                  taken: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                  ) -> FollowupResult:
    """Plan a follow-up sortie over the holes of a flight (``holes`` (J,) bool over the
    mission's target points, :func:`planning.plan.holes.find_holes`): the same viewpoints,
    buffers and airspace as any plan, rewards only on the holes, the restricted metres the
    flight used (``used_restricted_m`` label id -> m) counted against the limits
    (:func:`followup_mission`).

    The tour is budget-driven (the frontier's planner, :func:`plan_frontier`, at one budget:
    ``budget_m``, default L_eucl): as much of the holes' reconstructability as fits, and
    between equal coverage the shorter tour. λ is not used: it prices a metre against a
    surface point of the whole building, and the holes are the points the operator came back
    for. ``taken`` (positions (k, 3), yaw (k,), pitch (k,)): the photos already taken, which
    count towards the holes (``Views.prior``): a hole seen from one direction needs one more,
    not a fresh point's views; the plan's certainty is then the holes' after both flights
    (without ``taken``, the follow-up's alone). Holes that all candidate viewpoints in
    free, allowed airspace together would leave open (:func:`find_holes` over every one of
    them) are returned as ``unreachable``, not planned for; when that is every hole there is
    no plan."""
    holes = np.asarray(holes, bool)
    m = followup_mission(mission, used_restricted_m)
    site = prepare(m, progress, surface_mask=holes)
    if taken is not None:
        req = m.requirements
        flown = views_for_poses(*taken, site.target.points, site.target.normals, site.occluder,
                                m.camera, m.d_max_m, req.alpha_min_deg, req.alpha_max_deg)
        site.views = replace(site.views, prior=taken_coverage(flown, req.views_per_point))
        site.greedy = greedy_rewards(site.views, req.views_per_point)
    # A hole that every candidate viewpoint together would leave open cannot be closed.
    closable = ~find_holes(site.views, np.arange(site.views.n_views),
                           m.requirements.views_per_point, site.target.normals).mask
    unreachable = np.zeros(len(holes), bool)
    unreachable[np.flatnonzero(holes)[~closable]] = True
    if not closable.any():
        return FollowupResult(None, unreachable)
    budget = float(budget_m if budget_m is not None else m.optimization.max_length_m)
    with _Timer(site.timings, progress)("optimization"):
        tours = plan_frontier(site, (budget,))
    if not tours:
        raise InfeasiblePlan(f"no tour of at most {budget:.0f} m reaches the holes from home: "
                             "raise optimization.max_length_m or move the home closer")
    info = {"holes": int(holes.sum()), "unreachable": int(unreachable.sum()),
            "budget_m": round(budget, 1),
            "restricted_left_m": {L.name_of(k): round(v, 1)
                                  for k, v in m.airspace.restricted.items()}}
    return FollowupResult(_finish_plan(site, tours[0][1], "global", None, False, 0, progress,
                                       followup=info), unreachable)


def run_baselines(site: Site, exclude: str = "", random_seeds: int = 5
                  ) -> tuple[dict, dict]:
    """Metrics and curves of the baselines (not checked for emission, but safety reported)."""
    out, curves = {}, {}
    runs: list[tuple[str, Callable[[], Trajectory]]] = []
    if exclude != "nbv":
        runs.append(("nbv", lambda: plan_nbv(site)))
    if exclude != "circle":
        runs.append(("circle_30m", lambda: plan_circle(site, 30.0, 30.0)))
        runs.append(("circle_20m_r37", lambda: plan_circle(site, 37.0, 20.0)))
    for name, fn in runs:
        traj = fn()
        pred, _, curve = evaluate(site, traj)
        out[name] = _baseline_entry(site, traj, pred)
        curves[f"curve_{name}"] = curve
    if exclude != "random" and random_seeds > 0:
        entries = []
        for s in range(random_seeds):
            traj = plan_random(site, seed=s)
            pred, _, curve = evaluate(site, traj)
            entries.append(_baseline_entry(site, traj, pred))
            if s == 0:
                curves["curve_random"] = curve
        out["random"] = {k: float(np.mean([e[k] for e in entries]))
                         for k in ("path_length_m", "images", "certainty")}
        out["random"]["seeds"] = random_seeds
        out["random"]["safe"] = all(e["safe"] for e in entries)
    return out, curves


def _baseline_entry(site: Site, traj: Trajectory, pred: dict) -> dict:
    try:
        check_safety(site.mission, site.airspace, traj)
        safe, why = True, ""
    except InfeasiblePlan as e:
        safe, why = False, str(e)
    entry = {"path_length_m": traj.length_m, "images": traj.n_images,
             "certainty": pred["certainty"], "safe": safe}
    if why:
        entry["unsafe_reason"] = why
    return entry


def _mask_polygons(airspace: Airspace, mask: np.ndarray) -> list:
    f = airspace.field
    ii, jj = np.nonzero(mask)
    if len(ii) == 0:
        return []
    cells = shapely.box(f.x0 + ii * f.cell_m, f.y0 + jj * f.cell_m, f.x0 + (ii + 1) * f.cell_m,
                        f.y0 + (jj + 1) * f.cell_m)
    u = shapely.union_all(cells).simplify(f.cell_m * 0.5)
    polys = list(u.geoms) if hasattr(u, "geoms") else [u]
    return [p for p in polys if p.area >= 1.0]


def zones(site: Site) -> dict:
    """Prohibited and restricted zones as ENU polygons (for geofence, preview, report)."""
    a = site.airspace
    f = a.field
    out = {"prohibited": [], "restricted": []}
    for l in site.mission.airspace.prohibited:
        mask = f.over(l) & a.prohibited_cells
        for p in _mask_polygons(a, mask):
            out["prohibited"].append({"label": L.name_of(l),
                                        "polygon_enu": [list(c) for c in p.exterior.coords]})
    for l, lim in zip(a.restricted_labels, a.restricted_limits_m):
        for p in _mask_polygons(a, f.restricted_area(l)):      # the area lengths count over
            out["restricted"].append({"label": L.name_of(l), "limit_m": lim,
                                      "polygon_enu": [list(c) for c in p.exterior.coords]})
    return out


def _geofence(site: Site, traj: Trajectory, zone_polys: dict) -> dict:
    a, frame = site.airspace, site.frame
    home = np.asarray(site.mission.vehicle.home_enu_m, float)
    pts = np.vstack([traj.positions[:, :2], home[None, :2],
                     [[a.box_lo[0], a.box_lo[1]], [a.box_hi[0], a.box_hi[1]],
                      [a.box_lo[0], a.box_hi[1]], [a.box_hi[0], a.box_lo[1]]]])
    incl = MultiPoint(pts).convex_hull.buffer(5.0, join_style="mitre").simplify(0.5)
    incl_enu = [list(c) for c in incl.exterior.coords]
    # Exclusions: prohibited zones the path never enters (it keeps a margin off them).
    path = shapely.LineString(traj.positions[:, :2])
    excl_enu = []
    for z in zone_polys["prohibited"]:
        poly = shapely.Polygon(z["polygon_enu"])
        if poly.intersects(incl) and not poly.intersects(path):
            excl_enu.append([list(c) for c in poly.exterior.coords])

    def to_ll(coords):
        xy = np.asarray(coords, float)
        lat, lon, _ = frame.to_geodetic(np.column_stack([xy, np.zeros(len(xy))]))
        return [[float(a_), float(b_)] for a_, b_ in zip(lat, lon)]

    return {"inclusion": to_ll(incl_enu), "exclusions": [to_ll(e) for e in excl_enu],
            "inclusion_enu": incl_enu, "exclusions_enu": excl_enu,
            "max_altitude_m": site.mission.scene.origin_alt_m + site.mission.vehicle.max_altitude_m}


def _plan_metrics(site: Site, traj: Trajectory, restricted: dict, predicted: dict,
                  baselines: dict, timings: dict, connectivity: dict | None = None
                  ) -> PlanMetrics:
    """The plan's metrics: ``restricted`` (check_safety's metres per restricted label),
    ``predicted`` (evaluate), ``baselines`` (run_baselines), ``timings`` (stage -> s) and
    ``connectivity`` (connect_trajectory) as given; the rest measured here on ``traj``."""
    g, a = site.graph, site.airspace
    all_labels = tuple(sorted(int(x) for x in np.unique(a.field.top_label)))
    traversed = restricted_lengths(a, traj, all_labels)
    vlab = site.viewpoints.ground_label
    restricted_nodes = int((np.isin(vlab, a.restricted_labels)
                            | np.isin(L.base_label(vlab), a.restricted_labels)).sum())
    view_sem = g.w_sem[:g.n_view_edges]
    graph = GraphMetrics(
        nodes=int(len(site.viewpoints.positions_enu)), edges=int(g.n_view_edges),
        restricted_nodes=restricted_nodes,
        restricted_edges=int((view_sem.sum(axis=1) > 0).sum()) if view_sem.size else 0,
        rewarding_nodes=int((site.greedy.reward > 0).sum()))
    return PlanMetrics(
        path_length_m=traj.length_m, images=traj.n_images, restricted_length_m=restricted,
        traversed_length_m={L.name_of(l): float(t) for l, t in zip(all_labels, traversed)
                            if t > 0},
        prohibited_viewpoints=int(a.is_prohibited(traj.positions[traj.capture, :2]).sum()),
        predicted=predicted, flight_time_s=flight_time_s(site.mission, traj), graph=graph,
        baselines=baselines, timings_s=timings, connectivity=connectivity)


def _plan_json(site: Site, traj: Trajectory, planner: str, lambda_, metrics: PlanMetrics,
               safety: Safety, frontier_budget_m: float | None = None) -> dict:
    """plan.json of ``traj`` as a mapping (plan_file.write_plan_dir validates and writes it);
    ``metrics`` and ``safety`` are written as given, ``frontier_budget_m`` when given."""
    m, frame = site.mission, site.frame
    lat, lon, _ = frame.to_geodetic(traj.positions)
    wps = []
    for k in range(len(traj.positions)):
        e = traj.positions[k]
        wps.append({"enu_m": [round(float(x), 3) for x in e], "lat_deg": float(lat[k]),
                    "lon_deg": float(lon[k]), "alt_m": round(m.scene.origin_alt_m + float(e[2]), 3),
                    "yaw_deg": round(float(traj.yaw_deg[k]) % 360.0, 2),
                    "gimbal_pitch_deg": round(float(traj.pitch_deg[k]), 2),
                    "capture": bool(traj.capture[k]),
                    "viewpoint": int(traj.viewpoint[k]) if traj.viewpoint[k] >= 0 else None,
                    "kind": traj.kind[k]})
    zone_polys = zones(site)
    plan = {
        "frame": {"origin_lat_deg": frame.origin_lat_deg, "origin_lon_deg": frame.origin_lon_deg,
                  "origin_alt_m": frame.origin_alt_m},
        "waypoints": wps,
        "metrics": metrics.to_json(),
        "mission_file": str(m.path),
        "planner": planner,
        "lambda": m.optimization.lambda_ if lambda_ is None else lambda_,
        "camera": asdict(m.camera),
        "vehicle": asdict(m.vehicle),
        "geofence": _geofence(site, traj, zone_polys),
        "zones": zone_polys,
    }
    if frontier_budget_m is not None:
        plan["frontier_budget_m"] = round(float(frontier_budget_m), 1)
    plan["safety"] = safety.to_json()
    return plan


def _plan_arrays(site: Site, traj: Trajectory, per_point: dict, curves: dict) -> dict:
    g = site.graph
    arrays = {
        "proxy_points": site.proxy.points_enu.astype(np.float32),
        "proxy_labels": site.proxy.labels,
        "surface_points": site.target.points, "surface_normals": site.target.normals,
        "nodes_enu": site.viewpoints.positions_enu,
        "nodes_yaw_deg": site.views.yaw_deg, "nodes_pitch_deg": site.views.pitch_deg,
        "node_reward": site.greedy.reward,
        "edges": g.edges[:g.n_view_edges], "edge_w_eucl": g.w_eucl[:g.n_view_edges],
        "edge_w_sem": (g.w_sem[:g.n_view_edges].sum(axis=1) if g.w_sem.size
                       else np.zeros(g.n_view_edges)),
        "path_enu": traj.positions,
    }
    arrays.update(per_point)
    arrays.update(curves)
    return arrays


def write_plan_dir(out_dir: str | Path, result: PlanResult) -> Path:
    """Write plan.json and plan_data.npz (planning.plan_file: validated, atomic)."""
    return plan_file.write_plan_dir(out_dir, result.plan, result.arrays)


def assess_views(mission: Mission, positions_enu: np.ndarray, yaw_deg: np.ndarray,
                 pitch_deg: np.ndarray, site: Site | None = None) -> tuple[dict, dict]:
    """Score any set of camera poses with our quality model (e.g. an imported plan)."""
    site = site or prepare(mission)
    req = mission.requirements
    views = views_for_poses(positions_enu, yaw_deg, pitch_deg, site.target.points,
                            site.target.normals, site.occluder, mission.camera, mission.d_max_m,
                            req.alpha_min_deg, req.alpha_max_deg)
    return assess(views, np.arange(len(np.atleast_2d(positions_enu))), req.views_per_point,
                  mission.d_max_m, mission.camera)
