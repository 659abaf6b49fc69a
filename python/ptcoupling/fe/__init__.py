"""A small 3D frame finite-element module: build a chassis, take its modes, solve the full model.

- :class:`Frame` with :class:`BeamSection` and :class:`Material`: Euler-Bernoulli beams
  (consistent mass), flat four-node shells (``Frame.add_shells``: MITC4 bending and transverse
  shear, bilinear membrane, drilling stiffness, consistent mass; triangles too; see
  :mod:`ptcoupling.fe.shells`), lumped masses, springs and dampers, supports, Rayleigh damping;
  ``matrices()`` gives scipy.sparse K, M, C.
- :func:`modes` (also ``Frame.modes``): mass-normalised modes by shift-invert Lanczos, as a
  :class:`ptcoupling.ModalBasis`, with residual vectors at the DOFs given (``residual_dofs``).
- :func:`direct_response`: the coupled powertrain-chassis response in physical coordinates,
  the reference the condensed modal solution is checked against.
"""

from .direct import direct_response
from .frame import BeamSection, Frame, Material
from .eigen import modes

__all__ = ["BeamSection", "Frame", "Material", "direct_response", "modes"]
