"""The operator's workflow, one function per step, under both front ends: the command line
(:mod:`gcs.cli`, which parses options and prints) and the app (:mod:`gcs.app`, which shows).

::

    mission.toml ─ plan_exploration ─▶ explore/plan.json ─ fly ─▶ photos/
        photos/ ─ proxy_from_photos ─▶ proxy.ply      (or point cloud ─ import_proxy ─▶ proxy.ply)
    mission.toml + proxy.ply ─ plan_mission ─▶ DIR/plan.json ─ upload / fly ─▶ flight log, photos/
    DIR/plan.json + photos/ ─ plan_followup ─▶ OUT/holes.json + OUT/plan.json ─ upload / fly ─▶ ...

:mod:`.explore` (the exploration survey), :mod:`.proxy` (photos or an imported cloud → the
labelled proxy), :mod:`.plan` (the acquisition plan, its frontier, its report),
:mod:`.flight` (connect, upload, fly), :mod:`.followup` (the holes after a flight, the
follow-up plan). Each function takes plain arguments and an optional
``progress(stage)`` callback, returns a small result dataclass, raises the project's own
exceptions (:class:`planning.errors.PlanningError`, :class:`gcs.errors.LinkError`) and prints
nothing: no console, no terminal. The synthetic world is not known here: a caller that plans
over one passes its extent in (:func:`gcs.sim.world.scene_extent`).
"""

from .explore import ExplorationOutput, plan_exploration
from .followup import FollowupOutput, plan_followup
from .flight import (FLIGHT_FIGURES, FlightOutput, Sorties, UploadOutput, connect, fly,
                     params_line, prepare_sorties, upload)
from .plan import FRONTIER_STAGE, PlanOutput, plan_frontier, plan_mission
from .proxy import ProxyOutput, apply_road_overlays, import_proxy, proxy_from_import, proxy_from_photos

__all__ = ["ExplorationOutput", "plan_exploration",
           "FLIGHT_FIGURES", "FlightOutput", "Sorties", "UploadOutput", "connect", "fly",
           "params_line", "prepare_sorties", "upload",
           "FollowupOutput", "plan_followup",
           "FRONTIER_STAGE", "PlanOutput", "plan_frontier", "plan_mission",
           "ProxyOutput", "apply_road_overlays", "import_proxy", "proxy_from_import",
           "proxy_from_photos"]
