"""A tour made a flight and judged: :mod:`.trajectory` (the flown path, its safety check),
:mod:`.connectivity` (the capture overlap graph, transit photos), :mod:`.flight_time`,
:mod:`.safety` (the verdict written into and re-checked from a plan directory),
:mod:`.quality` (expected reconstructability per surface point) and :mod:`.exploration` (the
nadir survey that comes before any proxy)."""
