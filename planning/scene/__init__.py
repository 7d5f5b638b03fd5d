"""What the planner knows of the site: the proxy and the airspace made from it.

:mod:`.proxy` (the labelled point PLY contract), :mod:`.from_images` (exploration photos →
proxy), :mod:`.images` (photo files with GPS EXIF and pose sidecars), :mod:`.imports` (lidar,
CityJSON / OBJ city models, OSM roads → proxy), :mod:`.heightfield` (2.5D occupancy with
unknown cells), :mod:`.airspace` (buffers, prohibited / restricted cells, planning box),
:mod:`.completeness` (a proxy compared with a ground truth: what it has and what it misses).
"""
