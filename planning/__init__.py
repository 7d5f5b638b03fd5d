"""From a proxy of the site to a flyable, checked plan (Koch et al. 2019), and from photos to
that proxy.

The data flow, in the order an operator meets it:

1. exploration: :mod:`.exploration` plans the nadir survey; its photos come back from the
   vehicle (:mod:`gcs`) and :mod:`.scene.from_images` turns them into a labelled proxy
   (structure from motion in :mod:`.sfm`, labels voted from :mod:`.semantics.segmentation`);
   or :mod:`.scene.imports` reads lidar / a city model / OSM instead;
2. the proxy (:mod:`.scene.proxy`, the PLY contract) → :mod:`.scene.heightfield` (2.5D
   occupancy, unknown kept unknown) → :mod:`.scene.airspace` (buffers, prohibited and
   restricted airspace, the planning box);
3. the target (:mod:`.semantics.target`: one click → the building, completed to the ground);
4. viewpoints and visibility (:mod:`.viewpoints`), the camera graph (:mod:`.graph`), the
   heuristics and rewards (:mod:`.heuristics`, :mod:`.rewards`), the tour
   (:mod:`.orienteering`, :mod:`.polish`), quality (:mod:`.quality`), connectivity of the
   capture sequence (:mod:`.connectivity`), the flown path and its time (:mod:`.trajectory`,
   :mod:`.flight_time`); :mod:`.pipeline` runs them in order, :mod:`.baselines` gives NBV,
   random and orbits;
5. the plan directory (:mod:`.plan_file`: typed, schema-validated plan.json + plan_data.npz)
   and its safety verdict (:mod:`.plan_safety`), read by everything that flies or shows it.

Configuration is :mod:`.config` (the mission TOML); shared constants of the safety model are in
:mod:`.tolerances`. Nothing here talks to a vehicle (that is :mod:`gcs`) or knows the true
scene (that is :mod:`simworld`).
"""
