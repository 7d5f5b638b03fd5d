"""A small, contract-exact plan directory for the preview / report / export tests.

The scene is a box house (16 x 8 x 12 m) on a lawn, a street along its south side, a car, a
tree and a second (prohibited) building. The plan orbits the house at 14 m radius, 8 m up,
looking at the house, from a home point south-west of it. Quality arrays are computed from the
viewpoints with simple geometry (visibility by facing, distinct azimuth sectors of the viewing
rays, smallest angle to the normal, nearest distance), so the plots show a plausible spread.
Everything follows docs/CONTRACTS.md "plan directory"; ``plan.schema.json`` validates plan.json.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from planning import labels as L
from planning import plan_file
from planning.camera import CameraIntrinsics, yaw_pitch_from_forward
from planning.geodesy import LocalFrame
from planning.proxy.model import ProxyModel

from mission_text import mission_toml

ORIGIN = (48.1490, 11.5680, 520.0)
CAMERA = CameraIntrinsics(22.2, 14.6, 30.0, 750, 500)
HOUSE_MIN = np.array([-8.0, -4.0, 0.0])
HOUSE_MAX = np.array([8.0, 4.0, 12.0])
HOME = np.array([-20.0, -20.0, 0.0])
STREET_Y = (-16.0, -10.0)
OTHER_BUILDING = [[14.0, 12.0], [24.0, 12.0], [24.0, 22.0], [14.0, 22.0]]
STREET_POLY = [[-25.0, STREET_Y[0]], [25.0, STREET_Y[0]], [25.0, STREET_Y[1]], [-25.0, STREET_Y[1]]]
D_MAX_M = CAMERA.distance_for_gsd(0.02)


def _proxy(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Ground grid (lawn / street / car / tree / other building) plus the house roof."""
    # 0.5 m: a proxy sparser than the planner's 0.5 m airspace cells leaves holes in its
    # exclusion of the target roof from prohibited cells (planning/airspace/model.py).
    g = np.arange(-25.0, 25.01, 0.5)
    xx, yy = np.meshgrid(g, g)
    pts = np.stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)], axis=1)
    lab = np.full(len(pts), L.LOW_VEGETATION, np.uint8)
    x, y = pts[:, 0], pts[:, 1]
    lab[(y >= STREET_Y[0]) & (y <= STREET_Y[1])] = L.STREET
    car = (np.abs(x - 6.0) <= 2.0) & (np.abs(y + 8.0) <= 1.0)
    lab[car], pts[car, 2] = L.CAR, 1.5
    tree = np.hypot(x + 15.0, y - 12.0) <= 3.0
    lab[tree], pts[tree, 2] = L.TREE, 7.0
    other = (x >= 14) & (x <= 24) & (y >= 12) & (y <= 22)
    lab[other], pts[other, 2] = L.BUILDING, 9.0
    house = ((x >= HOUSE_MIN[0]) & (x <= HOUSE_MAX[0]) & (y >= HOUSE_MIN[1])
             & (y <= HOUSE_MAX[1]))
    lab[house], pts[house, 2] = L.BUILDING, HOUSE_MAX[2]
    pts[:, 2] += rng.normal(0.0, 0.05, len(pts))
    return pts, lab


def _house_surface(step_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(J, 3) points and outward normals on the four walls and the roof of the house."""
    pts, nrm = [], []
    lo, hi = HOUSE_MIN, HOUSE_MAX
    zs = np.arange(lo[2] + step_m / 2, hi[2], step_m)
    for axis, side in ((0, lo[0]), (0, hi[0]), (1, lo[1]), (1, hi[1])):
        other = 1 - axis
        ts = np.arange(lo[other] + step_m / 2, hi[other], step_m)
        tt, zz = np.meshgrid(ts, zs)
        p = np.zeros((tt.size, 3))
        p[:, axis], p[:, other], p[:, 2] = side, tt.ravel(), zz.ravel()
        n = np.zeros_like(p)
        n[:, axis] = -1.0 if side == lo[axis] else 1.0
        pts.append(p)
        nrm.append(n)
    xs = np.arange(lo[0] + step_m / 2, hi[0], step_m)
    ys = np.arange(lo[1] + step_m / 2, hi[1], step_m)
    xx, yy = np.meshgrid(xs, ys)
    pts.append(np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, hi[2])], axis=1))
    nrm.append(np.tile([0.0, 0.0, 1.0], (xx.size, 1)))
    return np.concatenate(pts), np.concatenate(nrm)


def _quality(surface: np.ndarray, normals: np.ndarray, views: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segments (8 azimuth sectors x 2 elevation bands), min angle, min distance, GSD."""
    d = views[None, :, :] - surface[:, None, :]                  # (J, V, 3) point -> camera
    dist = np.linalg.norm(d, axis=2)
    cosang = np.einsum("jvk,jk->jv", d, normals) / dist
    seen = (cosang > np.cos(np.radians(75.0))) & (dist < 2.5 * D_MAX_M)
    az = np.floor((np.degrees(np.arctan2(d[..., 1], d[..., 0])) % 360.0) / 45.0).astype(int)
    el = (d[..., 2] / dist > 0.5).astype(int)
    sector = np.where(seen, az * 2 + el, -1)
    segments = np.array([len(set(s[s >= 0])) for s in sector], dtype=np.int64)
    ang = np.degrees(np.arccos(np.clip(cosang, -1, 1)))
    min_angle = np.where(seen.any(1), np.where(seen, ang, np.inf).min(1), np.nan)
    min_dist = np.where(seen.any(1), np.where(seen, dist, np.inf).min(1), np.nan)
    gsd_cm = CAMERA.gsd_at(min_dist) * 100.0
    return segments, min_angle, min_dist, gsd_cm


def _curve(final_len: float, final_cert: float, k: int, shape: float) -> np.ndarray:
    s = np.linspace(0.0, 1.0, k)
    return np.stack([s * final_len, final_cert * (1 - np.exp(-shape * s)) / (1 - np.exp(-shape))],
                    axis=1)


def make_plan_dir(out: Path, *, baselines: bool = True, n_views: int = 12,
                  seed: int = 0) -> Path:
    """Write ``out/plan.json``, ``out/plan_data.npz`` and the mission (proxy.ply, mission.toml).

    ``baselines=False`` leaves out ``metrics.baselines`` and the baseline curves (a plan made
    without them) to test that readers cope with missing optional keys.
    """
    rng = np.random.default_rng(seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frame = LocalFrame.from_origin(*ORIGIN)

    proxy_pts, proxy_lab = _proxy(rng)
    ProxyModel(proxy_pts, proxy_lab).to_ply(out / "proxy.ply")
    (out / "mission.toml").write_text(mission_toml(
        origin=ORIGIN, seed_enu_m=(0.0, 0.0, 12.0),
        airspace={"prohibited": ["building"], "restricted": {"street": 60.0}},
        vehicle={"home_enu_m": HOME, "speed_m_s": 3.0}))

    # Camera graph: a ring of nodes at two heights, edges along and between the rings.
    ang = np.linspace(0.0, 2 * np.pi, n_views, endpoint=False) + np.pi * 1.25
    ring = lambda r, z: np.stack([r * np.cos(ang), r * np.sin(ang), np.full(n_views, z)], 1)
    nodes = np.concatenate([ring(14.0, 8.0), ring(12.0, 16.0)])
    centre = np.array([0.0, 0.0, 6.0])
    yaw, pitch = yaw_pitch_from_forward(centre - nodes)
    i = np.arange(n_views)
    edges = np.concatenate([np.stack([i, (i + 1) % n_views], 1),
                            np.stack([i + n_views, (i + 1) % n_views + n_views], 1),
                            np.stack([i, i + n_views], 1)]).astype(np.int64)
    w_eucl = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
    mid = (nodes[edges[:, 0]] + nodes[edges[:, 1]]) / 2
    over_street = (mid[:, 1] >= STREET_Y[0] - 3) & (mid[:, 1] <= STREET_Y[1] + 3)
    w_sem = np.where(over_street, w_eucl, 0.0)
    reward = rng.uniform(0.2, 1.0, len(nodes))

    # Path: home -> climb -> the lower ring once -> back over home -> land.
    order = list(range(n_views))
    climb = HOME + np.array([0.0, 0.0, 8.0])
    path = np.concatenate([HOME[None], climb[None], nodes[order], climb[None], HOME[None]])
    kinds = ["home", "transit"] + ["view"] * n_views + ["transit", "home"]
    vp_index: list[int | None] = [None, None] + order + [None, None]
    wp_yaw = np.concatenate([[0.0, 0.0], yaw[order], [0.0, 0.0]])
    wp_pitch = np.concatenate([[0.0, 0.0], pitch[order], [0.0, 0.0]])
    lat, lon, alt = frame.to_geodetic(path)
    waypoints = [{"enu_m": [float(v) for v in p], "lat_deg": float(la), "lon_deg": float(lo),
                  "alt_m": float(a), "yaw_deg": float(yw), "gimbal_pitch_deg": float(pt),
                  "capture": k == "view", "viewpoint": vi, "kind": k}
                 for p, la, lo, a, yw, pt, k, vi in zip(path, lat, lon, alt, wp_yaw, wp_pitch,
                                                          kinds, vp_index)]
    seg_len = np.linalg.norm(np.diff(path, axis=0), axis=1)
    length = float(seg_len.sum())
    mids = (path[1:] + path[:-1]) / 2
    street_len = float(seg_len[(mids[:, 1] >= STREET_Y[0]) & (mids[:, 1] <= STREET_Y[1])].sum())

    surface, normals = _house_surface()
    segments, min_angle, min_dist, gsd_cm = _quality(surface, normals, nodes[order])
    certainty = float(np.mean(np.minimum(segments, 3) / 3.0))

    inclusion_enu = [[-30.0, -30.0], [30.0, -30.0], [30.0, 30.0], [-30.0, 30.0]]
    to_ll = lambda poly: [[float(a), float(b)] for a, b in zip(
        *frame.to_geodetic(np.c_[np.asarray(poly), np.zeros(len(poly))])[:2])]
    metrics = {
        "path_length_m": length, "images": n_views,
        "restricted_length_m": {"street": street_len}, "prohibited_viewpoints": 0,
        "predicted": {"R": certainty * len(surface), "R_max": len(surface),
                      "certainty": certainty, "surface_points": len(surface),
                      "fraction_segments_ge_3": float(np.mean(segments >= 3)),
                      "fraction_angle_le_15": float(np.mean(np.nan_to_num(min_angle, nan=99) <= 15)),
                      "fraction_angle_le_30": float(np.mean(np.nan_to_num(min_angle, nan=99) <= 30)),
                      "fraction_distance_le_dmax": float(np.mean(
                          np.nan_to_num(min_dist, nan=1e9) <= D_MAX_M)),
                      "d_max_m": D_MAX_M},
        "timings_s": {"viewpoints": 0.5, "graph": 0.2, "optimization": 1.0},
        "flight_time_s": length / 3.0 + n_views * 1.0,
    }
    curves = {"curve_global": _curve(length, certainty, 20, 4.0)}
    if baselines:
        metrics["baselines"] = {
            "nbv": {"path_length_m": 1.6 * length, "images": 2 * n_views,
                    "certainty": 0.9 * certainty},
            "random": {"path_length_m": 2.5 * length, "images": 3 * n_views,
                       "certainty": 0.7 * certainty},
            "circle": {"path_length_m": 0.9 * length, "images": n_views,
                       "certainty": 0.6 * certainty}}
        for name, b in metrics["baselines"].items():
            curves[f"curve_{name}"] = _curve(b["path_length_m"], b["certainty"], 30, 2.0)

    plan = {
        "frame": {"origin_lat_deg": ORIGIN[0], "origin_lon_deg": ORIGIN[1],
                  "origin_alt_m": ORIGIN[2]},
        "mission_file": str((out / "mission.toml").resolve()),
        "planner": "global", "lambda": 1.0,
        "camera": {"sensor_width_mm": CAMERA.sensor_width_mm,
                   "sensor_height_mm": CAMERA.sensor_height_mm,
                   "focal_length_mm": CAMERA.focal_length_mm,
                   "image_width_px": CAMERA.image_width_px,
                   "image_height_px": CAMERA.image_height_px},
        "vehicle": {"home_enu_m": HOME.tolist(), "speed_m_s": 3.0, "min_altitude_m": 2.0,
                    "max_altitude_m": 120.0, "usable_flight_time_s": 1200.0,
                    "acceptance_radius_m": 1.0, "hold_s": 1.0, "max_mission_items": 500},
        "geofence": {"inclusion": to_ll(inclusion_enu), "exclusions": [to_ll(OTHER_BUILDING)],
                     "inclusion_enu": inclusion_enu, "exclusions_enu": [OTHER_BUILDING],
                     "max_altitude_m": ORIGIN[2] + 40.0},
        "zones": {"prohibited": [{"label": "building", "polygon_enu": OTHER_BUILDING}],
                  "restricted": [{"label": "street", "limit_m": 60.0,
                                  "polygon_enu": STREET_POLY}]},
        "waypoints": waypoints,
        "metrics": metrics,
    }
    plan_file.write_plan_dir(out, plan, dict(
        proxy_points=proxy_pts, proxy_labels=proxy_lab,
        surface_points=surface, surface_normals=normals, surface_segments=segments,
        surface_min_angle_deg=min_angle, surface_min_distance_m=min_dist,
        surface_gsd_cm=gsd_cm, nodes_enu=nodes, nodes_yaw_deg=yaw, nodes_pitch_deg=pitch,
        node_reward=reward, edges=edges, edge_w_eucl=w_eucl, edge_w_sem=w_sem,
        path_enu=path, **curves))
    return out
