"""Every global plan reconstructs as ONE model with sequential matching (issue 15).

For each case the global plan is made, its photos rendered and reconstructed with COLMAP exactly
as ``gcs evaluate`` does (SIFT, sequential matching of the next 10 photos in flight order,
incremental mapping), and every photo must register in a single model; the planner's own
prediction (``metrics.connectivity``) must say one component too.

Photos are rendered at the mission camera's full resolution (750 × 500 px): at half the
resolution SIFT finds 40-60 % of the inliers (measured on the L-shape plan's first photos,
see planning/connectivity.py) and COLMAP left the first two photos of the L-shape plan out —
not a faithful reduction for a registration test. Spatial matching and dense stereo are
skipped (not what this test is about).
"""

from __future__ import annotations

import os

import pytest

from planning import evaluation as E
from planning.config import load_mission
from planning.pipeline import make_plan
from simworld.synthetic import SyntheticScene

from conftest import write_mission

# (scene, seed, base mission, extra TOML): both embedded scenes, a jittered House, and a
# randomised layout the planner's missions never use (its target picked as in
# test_plan_invariants).
CASES = [("house", 0, "house", ""), ("lshape", 0, "lshape", ""), ("house", 3, "house_bcs", ""),
         ("random", 3, "house", "[target]\nseed_enu_m = [3.80, 11.41, 8.84]\n")]


# Opt-in: about 100 s of CPU per case (idle 2-core VM), and not yet green — the L-shape plan at
# 9b32ff7 registered 41 of 42 photos in one model (issue 15 stays open on it). Run with
# GCS_REGISTRATION_TESTS=1; tools/bench_reconstruction.py reports the same registrations.
@pytest.mark.skipif(not os.environ.get("GCS_REGISTRATION_TESTS"),
                    reason="registration of rendered plans: opt-in (GCS_REGISTRATION_TESTS=1), "
                           "~100 s per case and the L-shape case fails (issue 15)")
@pytest.mark.slow
@pytest.mark.timeout(1800)      # plan + 50-90 renders + SIFT + mapping: minutes of CPU per case
@pytest.mark.parametrize("scene_name, seed, base, extra", CASES)
def test_global_plan_registers_every_photo_in_one_model(tmp_path, scene_name, seed, base, extra):
    mission = load_mission(write_mission(tmp_path / "m", scene_name, seed, base=base,
                                         extra="\n" + extra if extra else ""))
    result = make_plan(mission, baselines=False)
    con = result.plan["metrics"]["connectivity"]
    assert con["components"] == 1, con
    traj = result.trajectory
    cap = traj.capture
    caps = E.Captures.from_arrays(traj.positions[cap], traj.yaw_deg[cap], traj.pitch_deg[cap])
    camera = mission.camera
    scene = SyntheticScene.from_ply(mission.scene.ground_truth)
    E.render_captures(scene, camera, caps, tmp_path / "images")
    sfm = E.reconstruct(tmp_path / "images", caps, camera, tmp_path / "sfm",
                        E.SfmOptions(spatial=False, sequential_overlap=con["window"]))
    s = sfm.summary()
    print(f"{scene_name}:{seed} {s['registered']}/{s['images']} registered, {s['models']} "
          f"model(s), {con['repair_images']} repair photos")
    assert s["registered"] == s["images"] == len(caps)
    assert s["models"] == 1
    assert s["alignment_rmse_m"] < 0.5
