"""Labels and the target: :mod:`.segmentation` (the small CNN on photos), :mod:`.voting`
(per-photo labels back-projected to proxy points), :mod:`.from_photos` (exploration photos →
labelled proxy: the SfM of :mod:`planning.proxy.sfm`, then the votes), :mod:`.osm` and
:mod:`.roads` (OpenStreetMap road types onto street points), :mod:`.target` (one click → the
target building, completed)."""
