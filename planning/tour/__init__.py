"""Which viewpoints to fly, in which order: :mod:`.graph` (the camera graph: overlap edges and
free-space transits), :mod:`.rewards` (submodular greedy → additive rewards), :mod:`.orienteering`
(the reward-collecting tour under a length budget, OR-Tools), :mod:`.polish` (local moves on the
true objective), :mod:`.baselines` (next-best-view, random walk, orbits)."""
