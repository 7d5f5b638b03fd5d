"""Mission → the exploration flight's plan directory (paper §3.2): ``gcs explore-plan`` and the
app's Plan exploration.

The nadir survey grid over the default area, checked against the mission's proxy and written
like any plan; the vehicle flies it (``gcs explore``), and ``gcs proxy`` turns its photos into
the proxy the acquisition plan needs (:mod:`gcs.workflow.proxy`). Over a simulated world the
area is clipped to the world's extent, which the caller supplies (``scene_extent``): this layer
does not know the synthetic world (:mod:`gcs.sim.world` does).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    import numpy as np

    from planning.config import Mission
    from planning.plan_file import Plan

    Extent = tuple[np.ndarray, np.ndarray]

Progress = Callable[[str], None]


@dataclass(frozen=True)
class ExplorationOutput:
    """An exploration plan written by :func:`plan_exploration`."""
    out: Path
    plan: dict          # plan.json as written
    typed: Plan         # the same, typed, with its safety verdict against the mission's proxy
    coverage: str       # one line: what the survey covers of what the planner will fly near

    def summary(self) -> dict:
        """The figures the operator sees (``gcs explore-plan``'s line, the app's panel):
        images, altitude_m, gsd_cm, front/side overlap, path_length_m, flight_time_s, safe,
        safety (the reasons when not safe) and coverage."""
        m, ex = self.plan["metrics"], self.plan["exploration"]
        pr = m["predicted"]
        return {"images": m["images"], "altitude_m": ex["altitude_m"], "gsd_cm": pr["gsd_cm"],
                "front_overlap": pr["front_overlap"], "side_overlap": pr["side_overlap"],
                "path_length_m": m["path_length_m"], "flight_time_s": m["flight_time_s"],
                "safe": self.typed.safety.safe, "safety": list(self.typed.safety.reasons),
                "coverage": self.coverage}


def plan_exploration(mission: Mission, out: Path, *, altitude_m: float | None = None,
                     front_overlap: float = 0.8, side_overlap: float = 0.7,
                     half_size_m: float | None = None,
                     scene_extent: Callable[[Mission], Extent | None] | None = None,
                     progress: Progress | None = None) -> ExplorationOutput:
    """The survey grid over ``half_size_m`` m around the target seed, or by default over the
    square the planner will fly near clipped to ``scene_extent(mission)`` ((3,) min and max
    ENU m, or None: a world that does not end; asked only for the default area), at
    ``altitude_m`` above ground (default 70 m, or the vehicle ceiling when lower), checked
    against the mission's proxy and written to ``out``. Raises PlanningError naming the option.

    ``progress(stage)``: "survey area", "survey grid", "safety check", "writing"."""
    from planning.plan.exploration import coverage_note, default_area, exploration_plan
    from planning.plan.safety import checked
    from planning.plan_file import write_plan_dir

    say = progress or (lambda stage: None)
    t0 = time.perf_counter()
    say("survey area")
    extent = None
    if half_size_m is None and scene_extent is not None:
        extent = scene_extent(mission)
    lo, hi = default_area(mission, extent, half_size_m)
    say("survey grid")
    plan = exploration_plan(mission, lo, hi, altitude_m, front_overlap, side_overlap)
    plan["metrics"]["timings_s"]["explore_plan"] = time.perf_counter() - t0
    say("safety check")
    typed = checked(plan, mission, source="exploration plan")
    say("writing")
    write_plan_dir(out, typed)
    return ExplorationOutput(Path(out), plan, typed, coverage_note(mission, lo, hi))
