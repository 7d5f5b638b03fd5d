"""Simulated vehicle on MAVSDK server components (see :mod:`gcs.sim.server`).

Run as ``python -m gcs.sim ...`` or ``gcs sim ...``; tests and ``gcs demo`` start it as a
separate process.
"""

from .server import SimConfig, run_simulator

__all__ = ["SimConfig", "run_simulator"]
