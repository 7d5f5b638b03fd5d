"""From photos of a site to a flyable, checked plan (Koch et al. 2019), one folder per stage.

The folders in the order the data flows (each imports only the ones before it; the picture is
``docs/layout.svg``, the rules ``tests/test_layout.py``):

0. the foundation, at this level: :mod:`.errors`, :mod:`.tolerances` (constants of the safety
   model), :mod:`.geodesy`, :mod:`.labels`, :mod:`.camera`, :mod:`.io_util`, :mod:`.config` (the
   mission TOML) and :mod:`.plan_file` (the plan contract: typed, schema-validated plan.json +
   plan_data.npz), which everything that flies or shows a plan reads;
1. :mod:`.photogrammetry`: COLMAP and stereo, used at both ends of a field day (the SfM of the
   exploration photos, the reconstruction of the acquisition photos);
2. :mod:`.proxy`: what the planner knows of the site (the labelled point PLY contract, photos,
   SfM, lidar / city-model / OSM imports, the 2.5D height field with unknown kept unknown);
3. :mod:`.semantics`: labels (the CNN, votes back-projected to 3D, OSM road types), the labelled
   proxy from photos, and the target (one click → the building, completed to the ground);
4. :mod:`.airspace`: buffers, prohibited and restricted airspace, the planning box, the
   take-off spot;
5. :mod:`.viewpoints`: viewpoints in free airspace, what each sees, the heuristics;
6. :mod:`.tour`: camera graph, submodular rewards, orienteering, polish, and the baselines;
7. :mod:`.plan`: the flown path and its safety verdict, capture connectivity, flight time,
   expected quality, and the exploration survey;
8. :mod:`.pipeline`: the stages run in order, mission → plan directory.

Nothing here talks to a vehicle (that is :mod:`gcs`) or knows the true scene (that is
:mod:`simworld`).
"""
