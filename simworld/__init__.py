"""The synthetic world: ground-truth scenes and what a camera over them would see.

Nothing in :mod:`planning` imports this package; the planner only ever sees a proxy. It is the
test bench around the planner: the simulator (:mod:`gcs.sim`) flies over it and takes photos,
the tests check plans against its true surfaces, the segmentation network is trained on its
renders, and evaluation reconstructs rendered photos of a plan and scores them against it.

- :mod:`.synthetic` — scene generator (House, L-shape, random layouts, large buildings) and the
  labelled-mesh PLY format of a ground truth;
- :mod:`.texture`, :mod:`.render` — procedural albedo, lit and shadowed rendering by ray casting
  (RGB, depth, labels per pixel);
- :mod:`.raycast_proxy` — a proxy made by casting nadir rays into the truth (what a perfect
  exploration would give: the reference the real photo path is compared with);
- :mod:`.exploration_photos` — an exploration plan's photos rendered into the vehicle's photo
  format, so photos → proxy runs without a vehicle;
- :mod:`.evaluation` — a plan's photos rendered, reconstructed by the planning side
  (:mod:`planning.photogrammetry.reconstruction`) and scored against the truth (Table 3 analogue,
  ``gcs evaluate``);
- :mod:`.path_truth` — what a flown path was really above (metres per true label, by a
  downward ray cast), the independent check of the planner's restricted metres.
"""
