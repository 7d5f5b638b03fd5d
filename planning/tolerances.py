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

# Horizontal margin (m) by which a restricted (soft) label's area grows before the metres flown
# above it are measured (planning.proxy.heightfield.restricted_area). The vehicle may be 1 m off
# its track (GNSS error, as PROHIBITED_MARGIN_M), and the proxy's label border is itself known
# only to one raster cell (RASTER_CELL_M = 0.5 m: a cell takes the label of one of its points,
# and a nadir proxy places a road's kerb only to about its point spacing). Measured on the
# embedded House and L-shape and 12 random layouts, true street (not under a building) lies at
# most 0.87 m outside the proxy's street area (tests/planning/plan/test_restricted_length.py pins that the
# grown area covers it). A proxy whose labels come from a coarser segmentation needs a larger
# value (not a mission key yet).
RESTRICTED_MARGIN_M = PROHIBITED_MARGIN_M + RASTER_CELL_M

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

# ---- Proxies from photos: what the proxy does not show is not free (issue 16) -------------
# A raster cell without any proxy point (a gap in the SfM height field: no texture, too few
# photos, a crown whose few features the filters dropped) is "unknown". A gap up to about twice
# this radius wide between observed cells is bridged conservatively: each cell within this
# distance (m) of support takes, per class, the HIGHEST support of that class around it, grown
# inward from the hole's border ring by ring (3 x 3 maximum over the cells known so far, not
# an object 1 m away behind observed ground) — so a gap in a roof takes the roof, a gap between a crown and the lawn takes the
# crown with the tree buffer. 1 m is the height field's own search radius (sfm.py), so a cell
# of a 0.5 m SfM proxy is never bridged across more than the densification already spans.
HOLE_FILL_RADIUS_M = 1.0
# Farther from support the cell stays unknown: a column of unlimited height that every
# viewpoint and leg keeps the LARGEST buffer of the mission from (any class could stand there).
# (Beyond the proxy's extent: clearance +inf, and within the survey-edge buffer of it -- the
# largest buffer unless [viewpoints] survey_edge_buffer_m accepts less; scene/airspace.py.)

# A point labelled as ground (street, lawn, water, ...) that stands more than this (m) above
# the local ground (the lowest observed surface within GROUND_WINDOW_M) is not ground: the
# segmentation mistook a crown, a hedge or a roof for lawn or street. Such points keep the
# buffers of what they may be (heightfield.RAISED_GROUND_MAY_BE: raised lawn the tree's) instead
# of the ground clearance. 2 m: no lawn, road or water rises so far above the ground around it;
# a car (1.5 m) need not be caught (its buffer is the general one, which the ground clearance
# matches in the embedded missions).
GROUND_LABEL_MAX_RISE_M = 2.0
# Half side (m) of the square window in which the local ground is the lowest observed surface:
# wider than a tree crown or a house (so the ground around them is in the window), narrow
# enough that 10 % terrain slopes stay within GROUND_LABEL_MAX_RISE_M over the half window.
GROUND_WINDOW_M = 8.0

# Take-off ground (planning.airspace.home.suggest_home, the take-off column of
# planning.airspace.model's obstacle clearance). A drone takes off from a paved yard as readily
# as from a lawn: what matters is a flat, reconstructed surface at the ground with nothing
# standing near the column, not the class name. So a cell counts as take-off ground when every
# proxy point in it lies within TAKEOFF_GROUND_RISE_M of the local ground and its label is a
# ground label or `other` -- the segmentation network's class for paved open ground (yards,
# aprons; random layouts pave 30 % of their ground with it). An `other` point there is then
# ground for the take-off column, not an obstacle with the general buffer. Building, tree and
# car labels never count, nor does an `other` point whose runner-up label (label doubt,
# VOTE_DOUBT_SHARE) is such an obstacle class; cells without proxy points (filled holes,
# unknown) never count: unknown is not free. Restricted labels stay last resorts
# (suggest_home). Airborne clearance is unchanged: `other` keeps the general buffer there.
# 0.5 m: a kerb (0.15 m) plus the height noise of a photo proxy at 70 m (measured on the
# L-shape's SfM proxy: 95 % of its street / `other` points within 0.24 / 0.17 m of the local
# ground below), well under a car (1.5 m) or a low wall; the site-wide guard of 0.5 m above
# the box's ground level (suggest_home) keeps the middle of a roof wider than the ground window
# from being its own local ground.
TAKEOFF_GROUND_RISE_M = 0.5
# The local ground for that test is the lowest surface within GROUND_WINDOW_M after a median over
# squares of this side (m): SfM leaves isolated low outliers (the L-shape's photo proxy has points
# 0.7 m below its ground), which the plain minimum of local_ground_z takes as the ground; a
# median over 5 x 5 cells ignores fewer than 13 such cells in any 2.5 m square.
TAKEOFF_GROUND_MEDIAN_M = 2.5

# Label doubt: a point whose runner-up label got at least this share of its votes (the proxy
# PLY's optional `runner_up` / `runner_up_support`) counts for both labels, so the planner keeps
# the larger of their buffers. A quarter: with 8-10 views per point, two or more photos that
# saw a tree where the majority saw lawn are evidence, not noise of one bad segmentation.
VOTE_DOUBT_SHARE = 0.25

# Safety invariants of plans made on a proxy from PHOTOS (tests/planning/proxy/test_proxy_safety.py): every
# airborne sample keeps its buffer from the TRUE surfaces less this (m). The SfM height field
# resolves edges to about the sparse point spacing (0.5-1 m at 60-70 m altitude), so a crown
# or roof edge may lie up to ~1 m outside the proxy's; on ray-cast proxies the tolerance is 0.5.
SFM_SAFETY_TOLERANCE_M = 1.5
