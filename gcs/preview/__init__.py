"""3D preview of a plan directory in meshcat: what will be flown, where, and how well it sees.

The scene is built as a list of :class:`SceneItem` (meshcat path, meshcat object, visible) by
pure functions over a plan directory read by :mod:`planning.plan_file` (docs/CONTRACTS.md), in the
mission's ENU frame (meshcat is z-up like ENU, so no axis swap):

- ``proxy``        the proxy cloud coloured by semantic label (paper Fig. 3 palette);
- ``surface``      the target's surface points coloured by predicted quality (distinct
                   observation segments, paper Fig. 10a, or achieved GSD);
- ``zones``        prohibited (red) and restricted (orange) zones as translucent prisms;
- ``graph``        camera-graph edges coloured by w_sem (hidden at start; toggle it in the
                   viewer's "Scene" menu) and ``nodes`` coloured by reward (hidden);
- ``path``         the flight path as a tube, ``frustums`` one camera pyramid per capture,
                   ``home`` a marker at the home point.

:func:`write_static_html` renders the scene with meshcat's own ``static_html`` (the viewer's
JavaScript inlined, the scene as data: URLs, so the file opens offline).
:class:`LivePreview` keeps a viewer open and adds the vehicle, reached items and photo
positions while ``gcs fly`` runs. meshcat's zmq server is a child process that outlives the
Visualizer; it is always stopped here by its pid.

Modules: :mod:`.geometry` (tube, frustum and prism meshes, pure numpy), :mod:`.scene` (the
scene items and display colours), :mod:`.viewer` (the meshcat viewer, static HTML),
:mod:`.live` (:class:`LivePreview`).
"""

from .geometry import FRUSTUM_DEPTH_M, frustum_segments, prism_mesh, tube_mesh
from .live import LivePreview
from .scene import (COLOR_BY, FRUSTUM_RGB, HOME_RGB, PATH_RGB, PHOTO_RGB, PROHIBITED_RGB,
                    REACHED_RGB, RESTRICTED_RGB, SEGMENT_RGB, VEHICLE_RGB, SceneItem,
                    scene_items, surface_colors)
from .viewer import write_static_html

__all__ = ["COLOR_BY", "FRUSTUM_DEPTH_M", "FRUSTUM_RGB", "HOME_RGB", "PATH_RGB", "PHOTO_RGB",
           "PROHIBITED_RGB", "REACHED_RGB", "RESTRICTED_RGB", "SEGMENT_RGB", "VEHICLE_RGB",
           "LivePreview", "SceneItem", "frustum_segments", "prism_mesh", "scene_items",
           "surface_colors", "tube_mesh", "write_static_html"]
