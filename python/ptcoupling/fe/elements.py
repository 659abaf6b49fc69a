"""3D Euler-Bernoulli frame elements: local stiffness and consistent mass, and their rotation.

All functions are vectorised over elements: arrays have a leading axis of length ``e``.
Element DOFs are ``(u, v, w, θx, θy, θz)`` at node 1 then node 2; local x runs from node 1 to
node 2, local z is the component of the element's orientation vector normal to x, local y = z × x.
``iy`` resists bending about local y (deflection along z), ``iz`` bending about local z
(deflection along y).
"""

from __future__ import annotations

from typing import Tuple

import numpy as np


def local_axes(start: np.ndarray, end: np.ndarray, orientation: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Element lengths (e,) and rotations R (e, 3, 3) whose rows are local x, y, z in global axes.

    Returns the lengths and R; raises ValueError naming the first element whose orientation is
    parallel to its axis (the caller turns it into an InputError with the element's node ids).
    """
    axis = end - start
    length = np.linalg.norm(axis, axis=1)
    ex = axis / length[:, None]
    # Local z: the orientation vector with its axial part removed.
    ez = orientation - np.einsum("ij,ij->i", orientation, ex)[:, None] * ex
    norm_z = np.linalg.norm(ez, axis=1)
    bad = norm_z <= 1e-6 * np.linalg.norm(orientation, axis=1)
    if bad.any():
        raise ValueError(int(np.flatnonzero(bad)[0]))
    ez /= norm_z[:, None]
    ey = np.cross(ez, ex)
    return length, np.stack([ex, ey, ez], axis=1)


def local_stiffness(length: np.ndarray, ea: np.ndarray, gj: np.ndarray, eiy: np.ndarray,
                    eiz: np.ndarray) -> np.ndarray:
    """Local stiffness matrices (e, 12, 12) of Euler-Bernoulli beams (N/m, N, N m/rad)."""
    e = length.size
    L, L2, L3 = length, length ** 2, length ** 3
    k = np.zeros((e, 12, 12))

    def put(i: int, j: int, value: np.ndarray) -> None:
        k[:, i, j] = value
        k[:, j, i] = value

    # Axial and torsion.
    for a, b, s in ((0, 6, ea / L), (3, 9, gj / L)):
        put(a, a, s)
        put(b, b, s)
        put(a, b, -s)
    # Bending in the local x-y plane (v, θz), resisted by iz.
    put(1, 1, 12 * eiz / L3); put(7, 7, 12 * eiz / L3); put(1, 7, -12 * eiz / L3)
    put(1, 5, 6 * eiz / L2); put(1, 11, 6 * eiz / L2); put(5, 7, -6 * eiz / L2); put(7, 11, -6 * eiz / L2)
    put(5, 5, 4 * eiz / L); put(11, 11, 4 * eiz / L); put(5, 11, 2 * eiz / L)
    # Bending in the local x-z plane (w, θy), resisted by iy (θy = -dw/dx flips the coupling signs).
    put(2, 2, 12 * eiy / L3); put(8, 8, 12 * eiy / L3); put(2, 8, -12 * eiy / L3)
    put(2, 4, -6 * eiy / L2); put(2, 10, -6 * eiy / L2); put(4, 8, 6 * eiy / L2); put(8, 10, 6 * eiy / L2)
    put(4, 4, 4 * eiy / L); put(10, 10, 4 * eiy / L); put(4, 10, 2 * eiy / L)
    return k


def local_consistent_mass(length: np.ndarray, mass_per_length: np.ndarray,
                          polar_inertia_per_length: np.ndarray) -> np.ndarray:
    """Local consistent mass matrices (e, 12, 12) (kg, kg m, kg m²).

    ``mass_per_length`` is ρA (kg/m), ``polar_inertia_per_length`` is ρ(Iy + Iz) (kg m).
    Bending uses the cubic Hermite shape functions (no rotary inertia of the section).
    """
    e = length.size
    L = length
    m = mass_per_length * L
    k = np.zeros((e, 12, 12))

    def put(i: int, j: int, value: np.ndarray) -> None:
        k[:, i, j] = value
        k[:, j, i] = value

    jt = polar_inertia_per_length * L
    for a, b, s in ((0, 6, m), (3, 9, jt)):
        put(a, a, s / 3)
        put(b, b, s / 3)
        put(a, b, s / 6)
    c = m / 420.0
    # (v, θz) at dofs 1, 5, 7, 11.
    put(1, 1, 156 * c); put(7, 7, 156 * c); put(1, 7, 54 * c)
    put(1, 5, 22 * L * c); put(1, 11, -13 * L * c); put(5, 7, 13 * L * c); put(7, 11, -22 * L * c)
    put(5, 5, 4 * L * L * c); put(11, 11, 4 * L * L * c); put(5, 11, -3 * L * L * c)
    # (w, θy) at dofs 2, 4, 8, 10: the same with the rotation sign flipped.
    put(2, 2, 156 * c); put(8, 8, 156 * c); put(2, 8, 54 * c)
    put(2, 4, -22 * L * c); put(2, 10, 13 * L * c); put(4, 8, -13 * L * c); put(8, 10, 22 * L * c)
    put(4, 4, 4 * L * L * c); put(10, 10, 4 * L * L * c); put(4, 10, -3 * L * L * c)
    return k


def to_global(matrices: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``Tᵀ k T`` with ``T = blockdiag(R, R, R, R)``, for (e, 12, 12) local matrices."""
    e = rotation.shape[0]
    t = np.zeros((e, 12, 12))
    for b in range(4):
        t[:, 3 * b:3 * b + 3, 3 * b:3 * b + 3] = rotation
    return np.einsum("eki,ekl,elj->eij", t, matrices, t, optimize=True)
