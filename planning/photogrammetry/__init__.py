"""Photos → cameras and points, used at both ends of a field day: :mod:`.colmap` (pycolmap:
features, matching with pose priors, incremental mapping, registration to the mission's ENU
frame), :mod:`.dense` (plane-sweep stereo on the CPU in torch, fused into a cloud), :mod:`.reconstruction`
(a flown plan's photos → sparse + dense model, scored by :mod:`simworld` against the truth).
The exploration's SfM (:mod:`planning.proxy.sfm`) is built on :mod:`.colmap`."""
