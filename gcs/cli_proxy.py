"""`gcs explore-plan`, `gcs render-exploration`, `gcs proxy`: exploration flight → proxy model.

Paper §3.2. ``explore-plan`` writes the nadir survey grid as a plan directory; the vehicle flies
it (or ``render-exploration`` renders its photos from a synthetic scene's ground truth, so the
path works without a vehicle); ``proxy`` turns the photos into a labelled proxy PLY that
``gcs plan`` reads: SfM (:mod:`planning.sfm`), labels voted from per-image segmentations
(:mod:`planning.semantics.voting`).

:func:`build_proxy` is the I/O edge of the proxy path (reads photos and label images, runs SfM in
a scratch folder); the commands are thin wrappers. Errors the user can fix print one line and
exit 2; outputs are written atomically (files) or swapped in whole (image folders).
"""

from __future__ import annotations

import contextlib
import logging
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import typer

from planning import labels as L
from planning.camera import forward_from_yaw_pitch
from planning.config import Mission, load_mission
from planning.errors import InputError, PlanningError
from planning.scene.proxy import ProxyModel

if TYPE_CHECKING:
    from planning.geodesy import LocalFrame

log = logging.getLogger(__name__)

# Photos farther than this from the mission origin belong to another site (wrong mission?).
MAX_SITE_RADIUS_M = 5000.0


def _frame(mission: Mission) -> LocalFrame:
    from planning.geodesy import LocalFrame   # pyproj: imported when a command needs it

    s = mission.scene
    return LocalFrame.from_origin(s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m)


# ---------------------------------------------------------------------------------------------
# Proxy from images


@dataclass(frozen=True, eq=False)
class ProxyResult:
    proxy: ProxyModel
    views: np.ndarray                # (n,) images seeing each point
    support: np.ndarray              # (n,) share of the winning label's votes
    arrays: dict                     # visibility and poses for the sidecar npz
    figures: dict                    # counts, RMS, timings


def segmentation_labeller() -> Callable[[np.ndarray], np.ndarray]:
    """The segmentation network's ``segment(rgb) -> labels`` (imported lazily: torch is heavy)."""
    from planning.semantics.segmentation import segment

    return segment


def build_proxy(image_dir: str | Path, mission: Mission, labels_from_render: bool = False,
                cell_m: float = 0.5, labeller: Callable[[np.ndarray], np.ndarray] | None = None,
                work_dir: str | Path | None = None, sfm_options=None,
                progress: Callable[[str], None] | None = None) -> ProxyResult:
    """Photos in ``image_dir`` → labelled proxy (see module docstring). ``sfm_options``:
    :class:`planning.sfm.SfmOptions` (default: its defaults). ``progress(stage)`` is called as
    each stage starts (``gcs app`` streams it to the page)."""
    from planning.scene import images as I

    progress = progress or (lambda stage: None)

    t0 = time.perf_counter()
    image_dir = Path(image_dir)
    frame = _frame(mission)
    cam = mission.camera
    paths = I.list_images(image_dir)
    progress(f"reading {len(paths)} photos")
    if len(paths) < 3:
        raise InputError(f"{len(paths)} photo(s); structure from motion needs at least 3 "
                         "overlapping photos (an exploration flight gives 10-30)",
                         source=str(image_dir))
    poses, rgbs = [], {}
    for p in paths:
        rgb = I.load_rgb(p)
        if rgb.shape[:2] != (cam.image_height_px, cam.image_width_px):
            raise InputError(f"photo is {rgb.shape[1]} x {rgb.shape[0]} px, the mission camera "
                             f"is {cam.image_width_px} x {cam.image_height_px} px ([camera] in "
                             f"{mission.path})", source=str(p))
        pose = I.read_pose(p, frame)
        dist = float(np.linalg.norm(pose.position_enu[:2]))
        if dist > MAX_SITE_RADIUS_M:
            raise InputError(f"GPS position is {dist / 1000:.1f} km from the mission origin; "
                             f"allowed within {MAX_SITE_RADIUS_M / 1000:.0f} km (wrong mission "
                             "file or photos from another site?)", source=str(p))
        poses.append(pose)
        rgbs[p.name] = rgb
    # Label images first: a missing network or label file fails before the expensive SfM.
    progress("labels from the rendered label images" if labels_from_render
             else "segmenting the photos")
    if labels_from_render:
        label_images = {n: I.read_label_image(image_dir, n, rgbs[n].shape[:2]) for n in rgbs}
    else:
        seg = labeller or segmentation_labeller()
        label_images = {n: np.asarray(seg(rgb), dtype=np.uint8) for n, rgb in rgbs.items()}
    t_read = time.perf_counter()
    # pycolmap only now: bad photos are reported without waiting for it to load.
    from planning import sfm
    from planning.semantics.voting import vote_labels

    names = [p.name for p in paths]
    gps = np.array([p.position_enu for p in poses])
    axes = np.array([forward_from_yaw_pitch(p.yaw_deg, p.pitch_deg)
                     if p.yaw_deg is not None and p.pitch_deg is not None else np.full(3, np.nan)
                     for p in poses])
    progress("structure from motion (pycolmap)")
    with (contextlib.nullcontext(work_dir) if work_dir is not None
          else tempfile.TemporaryDirectory(prefix="gcs-sfm-")) as work:
        model = sfm.run_sfm(image_dir, names, gps, cam, work, sfm_options or sfm.SfmOptions(),
                            axes_enu=axes)
    t_sfm = time.perf_counter()

    keep = sfm.clean_sparse(model)
    if keep.sum() < 20:
        raise InputError(f"structure from motion triangulated only {int(keep.sum())} reliable "
                         "points; the photos need texture and overlap", source=str(image_dir))
    progress("height field and visibility")
    hf = sfm.densify_height_field(model.points_enu[keep], model.colors[keep], cell_m=cell_m)
    points, colors = hf.nodes()
    indptr, cams = sfm.visibility(points, model.centres_enu, model.R_world_from_camera, cam,
                                  hf.mesh())
    t_dense = time.perf_counter()

    progress("label voting")
    votes = vote_labels(points, indptr, cams, model.centres_enu, model.R_world_from_camera, cam,
                        [label_images[n] for n in model.image_names])
    t_vote = time.perf_counter()
    views = np.diff(indptr)
    figures = {
        "images": len(names), "registered": len(model.image_names),
        "sparse_points": len(model.points_enu), "sparse_points_kept": int(keep.sum()),
        "proxy_points": len(points), "registration_rms_m": model.registration_rms_m,
        "mean_views": float(views.mean()) if len(views) else 0.0,
        "labels": {L.name_of(k): int(c) for k, c in
                   zip(*np.unique(votes.labels, return_counts=True))},
        "labels_from": "render" if labels_from_render else "segmentation",
        "timings_s": {"read_and_label": t_read - t0, "sfm": t_sfm - t_read,
                      "densify": t_dense - t_sfm, "labels": t_vote - t_dense,
                      "total": t_vote - t0},
    }
    arrays = {"image_names": np.array(model.image_names), "centres_enu": model.centres_enu,
              "R_world_from_camera": model.R_world_from_camera, "vis_indptr": indptr,
              "vis_cams": cams, "sparse_points_enu": model.points_enu,
              "sparse_track_indptr": model.track_indptr,
              "sparse_track_images": model.track_images}
    proxy = ProxyModel(points, votes.labels, colors, runner_up=votes.runner_up,
                       runner_up_support=votes.runner_up_support)
    return ProxyResult(proxy=proxy, views=views,
                       support=np.nan_to_num(votes.support, nan=0.0), arrays=arrays,
                       figures=figures)


def ground_truth_figures(proxy: ProxyModel, scene) -> dict:
    """How the proxy compares with a synthetic scene's ground truth: distance of its points to
    the surface, median height of the ground points, label agreement (overall and per true
    class: the share of points of that class labelled correctly) — all of which only judge the
    points the proxy has — and its completeness (:func:`proxy_completeness`: what it lacks)."""
    from planning.scene.render import renderer_for
    from planning.semantics.voting import agreement

    pts = proxy.points_enu
    dist, face = renderer_for(scene).closest(pts)
    truth = scene.face_labels[face]
    ground = np.isin(truth, (L.LOW_VEGETATION, L.STREET))
    return {"distance_to_gt_m": {"median": float(np.median(dist)),
                                 "p90": float(np.percentile(dist, 90)),
                                 "p95": float(np.percentile(dist, 95))},
            "ground_bias_m": float(np.median(pts[ground, 2])) if ground.any() else float("nan"),
            "label_agreement": agreement(proxy.labels, truth),
            "recall_per_class": {L.name_of(k): round(float(np.mean(proxy.labels[truth == k] == k)),
                                                     3) for k in np.unique(truth)},
            "completeness": proxy_completeness(proxy, scene)}


def proxy_completeness(proxy: ProxyModel, scene, cell_m: float = 0.5) -> dict:
    """:func:`planning.scene.completeness.completeness` of the raw proxy (highest point per
    cell) and of the occupancy the planner flies by, over the proxy's extent within the scene."""
    from planning.scene import completeness as C
    from planning.scene.heightfield import HeightField

    lo = np.maximum(proxy.points_enu.min(axis=0)[:2], scene.extent_min[:2])
    hi = np.minimum(proxy.points_enu.max(axis=0)[:2], scene.extent_max[:2])
    lo = np.floor(lo / cell_m) * cell_m
    tz, tl, tg = C.true_top_surface(scene, lo, hi, cell_m)
    raw = C.raw_top(proxy.points_enu, lo, tz.shape, cell_m)
    hf = HeightField.from_proxy(proxy, lo, hi, cell_m)
    known = hf.mapped & (~hf.unknown if hf.unknown is not None else True)
    return {"proxy": C.completeness(tz, tl, tg, raw, cell_m=cell_m),
            "occupancy": C.completeness(tz, tl, tg, hf.top_z, known, cell_m=cell_m)}


def completeness_lines(c: dict) -> list[str]:
    """Operator-readable lines of :func:`proxy_completeness`."""
    lines = []
    for name, what in (("proxy", "proxy points"), ("occupancy", "planner occupancy")):
        g = c[name]
        per = ", ".join(f"{k} {v['within_0.5m']:.0%}/{v['within_2m']:.0%}"
                        f" (missed {v['missed_2m']:.1%})"
                        for k, v in g["per_class"].items() if v["area_m2"] > 0)
        lines.append(f"completeness of the {what} (share of the true top surface within 0.5 m / "
                     f"2 m, and > 2 m above it): {per}; obstacles missed "
                     f"{g['obstacle_missed_m2']:.1f} of {g['obstacle_area_m2']:.0f} m² "
                     f"({g['obstacle_missed_beyond_edges_m2']:.1f} m² farther than 1 m from "
                     f"what the proxy has of them), unknown {g['unknown_m2']:.1f} m²")
    return lines


def write_proxy(result: ProxyResult, out: str | Path) -> Path:
    """``out`` (PLY with extra ``views`` uint16 and ``support`` float32) and
    ``<out stem>.views.npz`` (which images see which point, poses): both or neither."""
    from planning.io_util import atomic_path

    out = Path(out)
    side = out.with_suffix(".views.npz")
    with atomic_path(side) as tmp_side:
        with open(tmp_side, "wb") as fh:
            np.savez_compressed(fh, **result.arrays)
        result.proxy.to_ply(out, extra={"views": np.minimum(result.views, 65535).astype(np.uint16),
                                        "support": result.support.astype(np.float32)})
    return side


# ---------------------------------------------------------------------------------------------
# Rendering an exploration flight


def _scene_for(mission: Mission, scene_name: str | None):
    from planning.scene.synthetic import SyntheticScene, build_scene

    if scene_name:
        return build_scene(scene_name)
    if mission.scene.ground_truth is None:
        raise InputError("no ground truth to render: give --scene NAME or set [scene] "
                         "ground_truth in the mission", source=str(mission.path),
                         key="scene.ground_truth")
    return SyntheticScene.from_ply(mission.scene.ground_truth)


@contextlib.contextmanager
def _folder_swap(out: Path):
    """Yield a temp folder next to ``out``; on success it replaces ``out`` whole."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        yield tmp
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            out.rename(old / out.name)
            tmp.rename(out)
            shutil.rmtree(old)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def render_exploration(mission: Mission, plan, out: str | Path, scene_name: str | None,
                       gps_noise_m: float = 0.0, seed: int = 0) -> int:
    """Render the capture waypoints of ``plan`` (a Plan or plan.json mapping) into ``out``
    (JPEG + sidecar + labels/)."""
    from planning.plan_file import as_plan
    from planning.scene.images import write_image
    from planning.scene.render import renderer_for
    from planning.semantics.voting import NO_LABEL

    scene = _scene_for(mission, scene_name)
    r = renderer_for(scene)
    frame = _frame(mission)
    pos, yaw, pitch = as_plan(plan).captures()
    if len(pos) == 0:
        raise InputError("the plan has no capture waypoints", key="waypoints")
    if not 0.0 <= gps_noise_m <= 100.0:
        raise InputError(f"{gps_noise_m} out of range; allowed 0 .. 100 m", key="--gps-noise")
    rng = np.random.default_rng(seed)
    with _folder_swap(Path(out)) as tmp:
        for i, (c, y, p) in enumerate(zip(pos, yaw, pitch)):
            res = r.render(mission.camera, c, y, p)
            # Pixels that hit nothing carry no label (not "other"): they cast no vote.
            labels = np.where(np.isfinite(res.depth), res.labels, NO_LABEL).astype(np.uint8)
            # Consumer GNSS error on the recorded position (the photo is taken at the truth).
            gps = c + (rng.normal(0.0, gps_noise_m, 3) if gps_noise_m > 0 else 0.0)
            write_image(tmp, f"img_{i:04d}.jpg", res.rgb, gps, y, p, mission.camera, frame,
                        labels=labels)
    return len(pos)


def write_exploration_plan(mission: Mission, out: Path, altitude_m: float | None = None,
                           front_overlap: float = 0.8, side_overlap: float = 0.7,
                           half_size_m: float | None = None):
    """What ``gcs explore-plan`` does (also ``gcs app``'s): the survey grid over the default
    area (clipped to the ground-truth scene where there is one), checked against the mission's
    proxy, written to ``out``. Returns (plan dict, typed plan, coverage note)."""
    from planning.exploration import coverage_note, default_area, exploration_plan
    from planning.plan_file import write_plan_dir
    from planning.plan_safety import checked

    t0 = time.perf_counter()
    extent = None
    if half_size_m is None and mission.scene.ground_truth is not None:
        s = _scene_for(mission, None)
        extent = (s.extent_min, s.extent_max)
    lo, hi = default_area(mission, extent, half_size_m)
    plan = exploration_plan(mission, lo, hi, altitude_m, front_overlap, side_overlap)
    plan["metrics"]["timings_s"]["explore_plan"] = time.perf_counter() - t0
    typed = checked(plan, mission, source="exploration plan")
    write_plan_dir(out, typed)
    return plan, typed, coverage_note(mission, lo, hi)


# ---------------------------------------------------------------------------------------------
# Commands


def register(app: typer.Typer) -> None:
    from .cli import console, fail

    @app.command("explore-plan")
    def explore_plan(
        mission_file: Path = typer.Argument(..., help="mission TOML"),
        out: Path = typer.Option(..., "--out", help="plan directory to write (DIR/plan.json)"),
        altitude: float | None = typer.Option(
            None, "--altitude", help="survey height above ground, m (default 70, or the "
            "vehicle ceiling when lower)"),
        front_overlap: float = typer.Option(0.8, "--front-overlap", help="along-track overlap"),
        side_overlap: float = typer.Option(0.7, "--side-overlap", help="across-track overlap"),
        half_size: float | None = typer.Option(
            None, "--half-size", help="survey a square of this half side (m) around the "
            "target seed (default: the planning box + the largest buffer, within the "
            "ground-truth scene extent)"),
    ) -> None:
        """Nadir survey grid (exploration flight, paper §3.2) as DIR/plan.json."""
        from rich.markup import escape

        try:
            plan, typed, note = write_exploration_plan(load_mission(mission_file), out, altitude,
                                                       front_overlap, side_overlap, half_size)
            safety = typed.safety
        except PlanningError as e:
            raise fail(e)
        if not safety.safe:
            console.print(f"[bold red]not safe[/] against the mission's proxy: "
                          f"{escape('; '.join(safety.reasons))} (gcs fly refuses it without "
                          "--accept-unsafe)", highlight=False)
        m, ex = plan["metrics"], plan["exploration"]
        pr = m["predicted"]
        console.print(f"wrote [bold]{out / 'plan.json'}[/]: {m['images']} nadir photos at "
                      f"{ex['altitude_m']:.0f} m (GSD {pr['gsd_cm']:.1f} cm, overlap front "
                      f"{pr['front_overlap']:.0%} / side {pr['side_overlap']:.0%}), path "
                      f"{m['path_length_m']:.0f} m, ~{m['flight_time_s'] / 60:.1f} min")
        console.print(note)

    @app.command("render-exploration")
    def render_exploration_cmd(
        mission_file: Path = typer.Argument(..., help="mission TOML"),
        out: Path = typer.Option(..., "--out", help="image folder to write"),
        scene: str | None = typer.Option(
            None, "--scene", help="synthetic scene (house | lshape | random); default: the "
            "mission's [scene] ground_truth"),
        plan_file: Path | None = typer.Option(
            None, "--plan", help="plan directory or plan.json to render (default: plan the "
            "exploration grid)"),
        altitude: float | None = typer.Option(None, "--altitude", help="as explore-plan"),
        half_size: float | None = typer.Option(None, "--half-size", help="as explore-plan"),
        gps_noise: float = typer.Option(0.0, "--gps-noise", help="GNSS error (m, 1 sigma) "
                                        "added to the recorded positions"),
    ) -> None:
        """Render the exploration flight's photos (JPEG + GPS EXIF + pose JSON + labels/)."""
        from planning.exploration import default_area, exploration_plan
        from planning.plan_file import read_plan

        try:
            t0 = time.perf_counter()
            mission = load_mission(mission_file)
            if plan_file is not None:
                plan = read_plan(plan_file)
            else:
                s = _scene_for(mission, scene)
                lo, hi = default_area(mission, (s.extent_min, s.extent_max), half_size)
                plan = exploration_plan(mission, lo, hi, altitude)
            n = render_exploration(mission, plan, out, scene, gps_noise)
        except PlanningError as e:
            raise fail(e)
        console.print(f"wrote {n} photos to [bold]{out}[/] in {time.perf_counter() - t0:.1f} s")

    @app.command("proxy")
    def proxy_cmd(
        images: Path = typer.Argument(..., help="folder of exploration photos (JPEG, GPS EXIF)"),
        mission_file: Path = typer.Option(..., "--mission", help="mission TOML (frame, camera)"),
        out: Path = typer.Option(..., "--out", help="proxy PLY to write"),
        labels_from_render: bool = typer.Option(
            False, "--labels-from-render", help="label with the rendered label images in "
            "IMAGES/labels/ instead of the segmentation network (synthetic scenes)"),
        cell: float = typer.Option(0.5, "--cell", help="height-field grid spacing, m"),
    ) -> None:
        """Photos → labelled proxy PLY: SfM (pycolmap), 2.5D height field, label voting."""
        try:
            if not 0.05 <= cell <= 10.0:
                raise InputError(f"{cell} out of range; allowed 0.05 .. 10 m", key="--cell")
            mission = load_mission(mission_file)
            from planning.io_util import check_output_file
            check_output_file(out, inputs=(mission_file,))
            check_output_file(Path(out).with_suffix(".views.npz"))
            result = build_proxy(images, mission, labels_from_render, cell)
            side = write_proxy(result, out)
        except PlanningError as e:
            raise fail(e)
        f = result.figures
        console.print(
            f"wrote [bold]{out}[/] ({f['proxy_points']} points, labels from {f['labels_from']}) "
            f"and {side.name}: {f['registered']}/{f['images']} photos registered, "
            f"{f['sparse_points']} sparse points, GPS registration RMS "
            f"{f['registration_rms_m']:.3f} m, {f['mean_views']:.1f} views per point, "
            f"{f['timings_s']['total']:.1f} s")
        console.print("labels: " + ", ".join(f"{k} {v}" for k, v in f["labels"].items()))
        if mission.scene.ground_truth is not None and mission.scene.ground_truth.exists():
            try:
                g = ground_truth_figures(result.proxy, _scene_for(mission, None))
            except PlanningError as e:      # the proxy is written; the comparison is a bonus
                console.print(f"(no ground-truth comparison: {e})")
                return
            d = g["distance_to_gt_m"]
            console.print(
                f"vs ground truth ({mission.scene.ground_truth.name}): distance median "
                f"{d['median']:.3f} m, p90 {d['p90']:.3f} m; label agreement "
                f"{g['label_agreement']:.3f} (" + ", ".join(
                    f"{k} {v:.2f}" for k, v in g["recall_per_class"].items()) + ")")
            for line in completeness_lines(g["completeness"]):
                console.print(line)
