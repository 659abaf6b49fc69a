"""Worked examples: ready-made chassis, powertrain, mounts and load of the paper's two cases.

- :func:`beam_validation`: a rigid body on a small steel beam frame (228 DOF), the paper's
  validation case; small enough for a full dense modal basis and a direct physical solution.
- :func:`city_bus`: a 12 m city-bus chassis of beams, shell floor, side and roof panels and
  lumped masses (10 691 nodes, 64 146 DOF, 11 885 elements, Table 2's mass and inertias, about
  the paper's 270 modes below 60 Hz) with the paper's powertrain (Table 1), mounts (Table 3),
  suspension (Table 4) and 220 N m torque, its modes to 90 Hz with residual vectors;
  ``panels=False`` gives a smaller, faster bus of beams only. Its modal basis is cached on disk (see
  :func:`cache_folder`).

Both return an :class:`Example` (frame, basis, powertrain, mounts, load, outputs, sweep).
"""

from ._example import Example
from .beam import beam_validation
from .bus import bus_engine, cache_folder, city_bus

__all__ = ["Example", "beam_validation", "bus_engine", "cache_folder", "city_bus"]
