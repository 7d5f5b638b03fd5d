"""Every global plan reconstructs as ONE model with sequential matching (issue 15).

For each case the global plan is made, its photos rendered and reconstructed with COLMAP exactly
as ``gcs evaluate`` does (SIFT, sequential matching of the next 10 photos in flight order,
incremental mapping), and every photo must register in a single model; the planner's own
prediction (``metrics.connectivity``) must say one component too.

Photos are rendered at the mission camera's full resolution (750 × 500 px): at half the
resolution SIFT finds 40-60 % of the inliers (measured on the L-shape plan's first photos,
see planning/plan/connectivity.py) and COLMAP left the first two photos of the L-shape plan out —
not a faithful reduction for a registration test. Spatial matching and dense stereo are
skipped (not what this test is about).
"""

from __future__ import annotations

import os
import time

import pytest

from planning.photogrammetry import reconstruction as R
from planning.config import load_mission
from planning.pipeline import make_plan
from simworld import evaluation as E
from simworld.synthetic import SyntheticScene

from conftest import write_mission

# Opt-in cases: about 100 s of CPU each on an idle 2-core VM (15 min on the loaded one), more
# than `make test` (kept under 20 min on 2 cores) can pay for all five. Run them with
# GCS_REGISTRATION_TESTS=1; tools/bench_reconstruction.py reports the same registrations for the
# House plans. The L-shape plan at ee6ee5c registered 41 of 42 photos (its first photo hung on
# one neighbour); since the anchoring repair (planning/plan/connectivity.py) its plan drops that
# photo and the last one.
OPT_IN = pytest.mark.skipif(not os.environ.get("GCS_REGISTRATION_TESTS"),
                            reason="registration of rendered plans: opt-in "
                                   "(GCS_REGISTRATION_TESTS=1), ~100 s per case")

# (scene, seed, base mission, extra TOML): both embedded scenes, a jittered House, and two
# randomised layouts the planner's missions never use (seed 3's target as in
# test_plan_invariants; seed 8's seed point on its target's roof). The House (~80 photos) and
# random layout 8 (~31 photos, the cheapest case) ran by default; all five are opt-in now (the
# suite's 20 minutes went to the PX4 flights with a camera); the default suite keeps the
# registration of rendered photos in tests/planning/photogrammetry/test_evaluation.py.
# What each catches (checked once at 4aee3c7 by breaking the feature, then restored): the L-shape
# with the anchoring repair off (connectivity.repair_captures(anchor=False)) predicts 2
# unanchored captures and COLMAP registers 41 of 42; the House with its photos in a shuffled
# order registers all 78 in one model, but 4.1 m off the planned positions (the RMSE assertion);
# random layout 8 shuffled still registers all 31 within 0.5 m (a window of 10 spans a third of
# its photos), so it checks that a random layout's plan registers, not the flight order.
CASES = [pytest.param("house", 0, "house", "", id="house-0", marks=OPT_IN),
         pytest.param("lshape", 0, "lshape", "", id="lshape-0", marks=OPT_IN),
         pytest.param("house", 3, "house_bcs", "", id="house-3-bcs", marks=OPT_IN),
         pytest.param("random", 3, "house", "[target]\nseed_enu_m = [3.80, 11.41, 8.84]\n",
                      id="random-3", marks=OPT_IN),
         pytest.param("random", 8, "house", "[target]\nseed_enu_m = [0.89, -14.06, 5.0]\n",
                      id="random-8", marks=OPT_IN)]


@pytest.mark.slow
@pytest.mark.timeout(3600)      # plan + 30-90 renders + SIFT + mapping: 35 min on the loaded VM
@pytest.mark.parametrize("scene_name, seed, base, extra", CASES)
def test_global_plan_registers_every_photo_in_one_model(tmp_path, scene_name, seed, base, extra):
    mission = load_mission(write_mission(tmp_path / "m", scene_name, seed, base=base,
                                         extra="\n" + extra if extra else ""))
    result = make_plan(mission, baselines=False)
    con = result.plan["metrics"]["connectivity"]
    assert con["components"] == 1 and con["unanchored_captures"] == 0, con
    traj = result.trajectory
    cap = traj.capture
    caps = R.Captures.from_arrays(traj.positions[cap], traj.yaw_deg[cap], traj.pitch_deg[cap])
    camera = mission.camera
    scene = SyntheticScene.from_ply(mission.scene.ground_truth)
    t0 = time.perf_counter()
    E.render_captures(scene, camera, caps, tmp_path / "images")
    t_render = time.perf_counter() - t0
    sfm = R.reconstruct(tmp_path / "images", caps, camera, tmp_path / "sfm",
                        R.ReconstructionOptions(spatial=False, sequential_overlap=con["window"]))
    s = sfm.summary()
    print(f"{scene_name}:{seed} {s['registered']}/{s['images']} registered, {s['models']} "
          f"model(s), {con['repair_images']} repair photos, {con['repair_dropped_images']} dropped; "
          f"render {t_render:.0f} s, " + ", ".join(f"{k} {v:.0f} s" for k, v in sfm.timings_s.items()))
    assert s["registered"] == s["images"] == len(caps)
    assert s["models"] == 1
    assert s["alignment_rmse_m"] < 0.5
