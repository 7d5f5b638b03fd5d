"""What the planner knows of the site before it plans.

:mod:`.model` (the labelled point PLY contract), :mod:`.photos` (photo files with GPS EXIF and
pose sidecars), :mod:`.sfm` (exploration photos → sparse points registered to ENU → a densified
height field), :mod:`.source` (a point cloud with its origin, shared by the importers),
:mod:`.imports` (lidar, OBJ models, OSM roads → proxy), :mod:`.cityjson` (CityJSON city
models), :mod:`.heightfield` (2.5D occupancy with unknown cells, what the airspace is built on).
"""
