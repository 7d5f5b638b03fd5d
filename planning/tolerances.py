"""Numerical tolerances and fixed modelling choices, each with its reason. One place to look.

Everything here is a choice the paper leaves open; mission files override the user-facing ones.
"""

# Height-field raster of the proxy (occupancy, clearance and ray-casting mesh). 0.5 m is finer
# than the exploration proxy's point spacing (~0.3 m voxels at 7 cm GSD) can resolve reliably,
# and coarse enough to keep a 100 m site at 40 k cells.
RASTER_CELL_M = 0.5

# A proxy point observed from above hides what lies below it: the occupancy model treats the
# whole column under every observed surface point as solid (2.5D). This keeps viewpoints out of
# tree crowns (only the top of a crown is seen), from under roof eaves and balconies, and off
# thin trunks hidden by their crown. Cost: no viewpoints under overhangs, which is also safer.
COLUMN_OCCUPANCY = True

# Horizontal margin (m) around prohibited ground cells: GNSS error plus wind drift of a small
# multicopter. A viewpoint or leg within this margin of a prohibited cell counts as above it.
PROHIBITED_MARGIN_M = 1.0

# Segment sampling step (m) for leg checks against rasters. Every point of a leg lies within
# half a step of a checked sample, and each sample keeps its full buffer from anything in any
# cell (buffers are measured between cells), so a leg keeps its buffer less at most 5 cm.
# (Checking samples against the 3 x 3 maximum instead removed the last 5 cm but cost the House
# 3 % of its edges and 10 % of its objective.)
LEG_STEP_M = 0.1

# A surface point counts as visible from a viewpoint when the ray toward it first hits the proxy
# surface no nearer than this (m) before the point: the point lies on that surface, which the
# height-field mesh represents only to within about a raster-cell diagonal.
VISIBILITY_TOLERANCE_M = 0.8

# A nadir proxy does not see the ground under parked cars and tree crowns. For "metres above
# street" (and prohibited ground labels) such cells take the nearest observed ground label up
# to this distance (m): half a car's length fits easily, and most crowns over a road are within.
GROUND_BENEATH_FILL_M = 6.0

# Shortest paths between reward nodes prefer detours around restricted (soft) airspace: each
# metre above restricted labels costs this many metres of detour when routing between nodes.
SEMANTIC_DETOUR_WEIGHT = 2.0

# Unit of reward in the orienteering: one fully reconstructable surface patch of this area (m²)
# — a point of S at the default 0.6 m spacing. Rewards are rescaled by spacing² / this, so λ
# keeps its meaning (metres of flight worth one patch) when a mission changes the spacing.
REWARD_PATCH_M2 = 0.36

# Integer scaling of rewards and distances for OR-Tools (it works in int64).
SOLVER_SCALE = 1000

# Rewards below this are not worth a detour and are left out of the orienteering node set.
MIN_REWARD = 1e-3
# At most this many reward nodes enter the orienteering (the largest rewards): the matrices and
# the insertion heuristic grow quadratically, and the tail is photographed in passing anyway.
MAX_REWARD_NODES = 700

# Costly invariant re-checks, on in the tests (tests/conftest.py): planning.plan_file checks
# every waypoint's lat/lon/alt against its ENU position through the frame and reads back each
# plan directory it writes, which must give the same plan.
strict = False
