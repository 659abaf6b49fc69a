"""Flat four-node shell elements (MITC4 bending, bilinear membrane, drilling): geometry,
local stiffness and consistent mass, and their rotation to global axes.

All functions are vectorised over elements: arrays have a leading axis of length ``e``.

Geometry and local axes
-----------------------
The nodes 1..4 of an element are ``X_i`` (global, m). The diagonals ``d1 = X3 - X1`` and
``d2 = X4 - X2`` span the element's mean plane; its normal is ``e3 = d1 × d2 / |d1 × d2|``,
``e1`` is along ``d̂1 - d̂2`` and ``e2`` along ``d̂1 + d̂2`` (the unit diagonals' difference and
bisector: orthogonal because both have unit length, and ``e1 × e2 = e3``). Whatever the order
of the nodes in the model, they then run counter-clockwise about ``e3``. The mean plane passes
through the centroid ``Xc`` of the four nodes; node i sits at ``(x_i, y_i) = ((X_i - Xc)·e1,
(X_i - Xc)·e2)`` in it and ``h_i = (X_i - Xc)·e3`` off it. Both diagonals lie in the plane, so
``h1 = h3 = -h2 = -h4``: a quad whose nodes are not coplanar (warped) is modelled by its flat
projection, tied to its nodes by rigid links of length ``h_i`` along ``e3`` (below), which keeps
every rigid-body motion of the warped element stress-free. The warping itself is otherwise
ignored.

A triangle is the quad with its 4th node equal to its 3rd (``e3`` is then the triangle's normal,
and h = 0). The collapsed bilinear functions ``N1, N2, N3 + N4`` are its barycentric coordinates,
so with the same 2 × 2 Gauss points (exact here) its membrane part is the constant-strain
triangle, its curvatures are constant and its mass is the linear triangle's. Only its transverse
shear differs: the collapsed MITC4 locks (it ties the collapsed edge's shear to zero), so
triangles take the MITC3 field instead (Lee & Bathe 2004, "Development of MITC isotropic
triangular shell finite elements", Computers & Structures 82, 945-962; see
``_triangle_shear``). Linear rotations with one tangential shear constraint per edge are still
over-constrained in the thin limit (a triangle mesh has about as many edges as nodes have
(w, θx, θy) DOFs), so their shear modulus is scaled by ``t² / (t² + α h²)``, h the longest edge,
``α = TRIANGLE_STABILISATION`` (the shear stabilisation of Lyly, Stenberg & Vihinen, 1993): it
tends to 1 for thick plates and makes the shear energy scale like the bending energy for thin
ones. Quads are the better element; triangles are for filling a mesh.

Local DOFs and sign conventions
-------------------------------
Per node ``(u, v, w, θx, θy, θz)``: displacements along and right-handed rotations about e1, e2,
e3. A fibre through the thickness at distance z from the mid-surface moves by
``θ × (0, 0, z) = z (θy, -θx, 0)``, so the Mindlin section rotations are ``βx = θy`` and
``βy = -θx`` (Kirchhoff limit: ``θy = -∂w/∂x``, ``θx = ∂w/∂y``, the beams' convention).
Natural coordinates: node 1 at (ξ, η) = (-1, -1), 2 at (1, -1), 3 at (1, 1), 4 at (-1, 1),
``N_i = (1 + ξ ξ_i)(1 + η η_i)/4``; ``J = [[x,ξ y,ξ], [x,η y,η]]`` and ``∇_x = J⁻¹ ∇_ξ``.

Strains (rows of the B matrices; ``N_i,x`` etc. the Cartesian derivatives):

- membrane (plane stress): ``εxx = u,x``, ``εyy = v,y``, ``γxy = u,y + v,x``, with
  ``C_m = E t / (1 - ν²) [[1, ν, 0], [ν, 1, 0], [0, 0, (1 - ν)/2]]``;
- bending: ``κxx = βx,x = θy,x``, ``κyy = βy,y = -θx,y``, ``κxy = βx,y + βy,x = θy,y - θx,x``,
  with ``D_b = C_m t²/12`` (``D = E t³ / (12 (1 - ν²))``);
- transverse shear: ``γxz = w,x + θy``, ``γyz = w,y - θx`` with ``C_s = k G t I``, k = 5/6,
  through the MITC4 assumed strain (Dvorkin & Bathe 1984, Bathe & Dvorkin 1985): the covariant
  components ``γ_ξz = w,ξ + θy x,ξ - θx y,ξ`` and ``γ_ηz = w,η + θy x,η - θx y,η`` are computed
  from the interpolated displacements at the tying points, the edge midpoints A (0, 1),
  C (0, -1) for ``γ_ξz`` and D (1, 0), B (-1, 0) for ``γ_ηz``, and interpolated as
  ``γ̃_ξz = (1 + η)/2 γ_ξz^A + (1 - η)/2 γ_ξz^C``, ``γ̃_ηz = (1 + ξ)/2 γ_ηz^D + (1 - ξ)/2 γ_ηz^B``;
  at a Gauss point ``(γxz, γyz) = J⁻¹ (γ̃_ξz, γ̃_ηz)``. A constant-curvature field has a
  transverse shear that varies linearly along each edge, not through the element as the
  bilinear interpolation would make it: the assumed field removes the spurious shear energy
  that locks the plain bilinear Mindlin plate when t/h is small;
- drilling (Hughes & Brezzi style): the penalty energy ``γ_d t/2 ∫ (θz - ω)² dA`` with the in-plane
  rotation ``ω = (v,x - u,y)/2`` and ``γ_d = DRILLING · G``. It vanishes for every rigid motion
  (a rotation about e3 has ``θz = ω``), so a free shell keeps exactly six zero-energy modes,
  while it ties every θz to the membrane: no node has a free rotation about its normal. It does
  not touch the bending of a flat plate (which involves only w, θx, θy), so flat-plate bending
  does not depend on it; where shells meet at an angle or carry beams it is small against the
  membrane and bending stiffness it couples to.

All parts are integrated with 2 × 2 Gauss points (exact for the consistent mass and the area).

Mass (consistent, the same bilinear functions): ``m = ρ t + m_ns`` per area on u, v, w and
``m t²/12`` on θx, θy (rotary inertia of the section; the non-structural mass is taken as spread
through the thickness, so the whole mass matrix scales with m) and, to keep the mass matrix
positive definite on nodes that only shells hold, the same ``m t²/12`` on θz, which has no
physical inertia. The rotary terms change no translational mass: ``Σ M`` over a rigid
translation is exactly ``m · area``.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

#: Drilling penalty ``γ_d = DRILLING · G`` (see the module docstring).
DRILLING = 1e-3
#: Shear stabilisation of the triangles: their shear modulus is scaled by t²/(t² + α h²).
TRIANGLE_STABILISATION = 0.1
#: Shear correction factor of the Mindlin plate.
SHEAR_FACTOR = 5.0 / 6.0
#: Largest node offset from the mean plane accepted, as a fraction of the mean diagonal length.
MAX_WARP = 0.1
#: Smallest sine of an interior angle accepted (about 1°): below it the element is concave or
#: close to a straight angle, and its Jacobian vanishes or changes sign inside it.
MIN_CORNER_SINE = np.sin(np.radians(1.0))

_G = 1.0 / np.sqrt(3.0)
#: Natural coordinates of the nodes (4, 2) and of the 2 × 2 Gauss points (4, 2), unit weights.
NODES = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
GAUSS = np.array([[-_G, -_G], [_G, -_G], [_G, _G], [-_G, _G]])
#: MITC4 tying points (A, C for γ_ξz; D, B for γ_ηz) and the natural direction of each.
TYING = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]])
TYING_DIRECTION = np.array([0, 0, 1, 1])


def shape_functions(points: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Bilinear ``N`` (p, 4) and ``∂N/∂(ξ, η)`` (p, 4, 2) at natural ``points`` (p, 2)."""
    xi, eta = points[:, 0:1], points[:, 1:2]
    n = 0.25 * (1 + xi * NODES[:, 0]) * (1 + eta * NODES[:, 1])
    dxi = 0.25 * NODES[:, 0] * (1 + eta * NODES[:, 1])
    deta = 0.25 * NODES[:, 1] * (1 + xi * NODES[:, 0])
    return n, np.stack([dxi, deta], axis=2)


def geometry(xyz: np.ndarray, triangle: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Local axes and in-plane coordinates of elements with nodes ``xyz`` (e, 4, 3) in m.

    ``triangle`` (e,) marks the elements whose 4th node is their 3rd. Returns the rotations R
    (e, 3, 3) whose rows are e1, e2, e3 in global axes, the local coordinates (e, 4, 2), the
    offsets h (e, 4) of the nodes from the mean plane (m) and the areas (e,) in m².

    Raises ValueError ``(k, reason)`` for the first element k that is collapsed (zero area),
    concave or nearly so, or warped by more than ``MAX_WARP``; the caller names its node ids.
    """
    d1 = xyz[:, 2] - xyz[:, 0]
    d2 = xyz[:, 3] - xyz[:, 1]
    l1 = np.linalg.norm(d1, axis=1)
    l2 = np.linalg.norm(d2, axis=1)
    normal = np.cross(d1, d2)
    twice_area = np.linalg.norm(normal, axis=1)
    scale = np.maximum(l1, l2)
    collapsed = ~(twice_area > 1e-12 * scale ** 2)
    if collapsed.any():
        raise ValueError(int(np.flatnonzero(collapsed)[0]), "has zero area (collapsed, coincident nodes, or nodes out of order)")
    e3 = normal / twice_area[:, None]
    a, b = d1 / l1[:, None], d2 / l2[:, None]
    e1 = a - b
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(e3, e1)
    rot = np.stack([e1, e2, e3], axis=1)
    rel = xyz - xyz.mean(axis=1, keepdims=True)
    local = np.einsum("eab,enb->ena", rot, rel)
    xy, h = local[:, :, :2], local[:, :, 2]
    warp = np.abs(h).max(axis=1) / (0.5 * (l1 + l2))
    bad = warp > MAX_WARP
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(k, f"is warped: a node is {warp[k]:.3g} diagonal lengths off the mean plane "
                            f"(at most {MAX_WARP:g}); subdivide it")
    # Signed sine of each interior angle (counter-clockwise about e3 by construction).
    quad_next, quad_prev = np.array([1, 2, 3, 0]), np.array([3, 0, 1, 2])
    tri_next, tri_prev = np.array([1, 2, 0, 0]), np.array([2, 0, 1, 1])
    nxt = np.where(triangle[:, None], tri_next, quad_next)
    prv = np.where(triangle[:, None], tri_prev, quad_prev)
    rows = np.arange(xy.shape[0])[:, None]
    ea = xy[rows, nxt] - xy
    eb = xy[rows, prv] - xy
    cross = ea[..., 0] * eb[..., 1] - ea[..., 1] * eb[..., 0]
    sine = cross / np.maximum(np.linalg.norm(ea, axis=2) * np.linalg.norm(eb, axis=2), 1e-300)
    sine[triangle, 3] = 1.0           # node 4 of a triangle is node 3, already checked
    worst = sine.min(axis=1)
    bad = worst < MIN_CORNER_SINE
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        node = int(np.argmin(sine[k]))
        raise ValueError(k, f"is concave or nearly degenerate at its node {node + 1} "
                            f"(interior angle {np.degrees(np.arcsin(np.clip(sine[k, node], -1, 1))):.3g}° "
                            "by its sine, or beyond 180°)")
    return rot, xy, h, 0.5 * twice_area


def _jacobian(xy: np.ndarray, dn: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``J⁻¹`` (e, p, 2, 2), ``det J`` (e, p) and ``∂N/∂(x, y)`` (e, p, 4, 2) at p points."""
    jac = np.einsum("pia,eib->epab", dn, xy)
    det = jac[..., 0, 0] * jac[..., 1, 1] - jac[..., 0, 1] * jac[..., 1, 0]
    inv = np.empty_like(jac)
    inv[..., 0, 0] = jac[..., 1, 1] / det
    inv[..., 1, 1] = jac[..., 0, 0] / det
    inv[..., 0, 1] = -jac[..., 0, 1] / det
    inv[..., 1, 0] = -jac[..., 1, 0] / det
    dndx = np.einsum("epba,pia->epib", inv, dn)
    return inv, det, dndx


def local_stiffness(xy: np.ndarray, thickness: np.ndarray, young: float, poisson: float,
                    triangle: Optional[np.ndarray] = None, drilling: float = DRILLING) -> np.ndarray:
    """Local stiffness matrices (e, 24, 24) of flat shells with local node coordinates ``xy``
    (e, 4, 2) in m and ``thickness`` (e,) in m (N/m, N, N m/rad).

    ``triangle`` (e,) marks the triangles (4th node = 3rd), whose transverse shear is the
    MITC3 field instead of MITC4's; ``drilling`` scales the drilling penalty on G.
    """
    e = xy.shape[0]
    t = thickness
    shear = young / (2.0 * (1.0 + poisson))
    n, dn = shape_functions(GAUSS)
    inv, det, dndx = _jacobian(xy, dn)
    p = GAUSS.shape[0]
    nx, ny = dndx[..., 0], dndx[..., 1]            # (e, p, 4)

    # Membrane, bending and drilling rows at the Gauss points; columns 6 i + c.
    bm = np.zeros((e, p, 3, 4, 6))
    bm[:, :, 0, :, 0] = nx
    bm[:, :, 1, :, 1] = ny
    bm[:, :, 2, :, 0] = ny
    bm[:, :, 2, :, 1] = nx
    bb = np.zeros((e, p, 3, 4, 6))
    bb[:, :, 0, :, 4] = nx                          # κxx = θy,x
    bb[:, :, 1, :, 3] = -ny                         # κyy = -θx,y
    bb[:, :, 2, :, 4] = ny                          # κxy = θy,y - θx,x
    bb[:, :, 2, :, 3] = -nx
    bd = np.zeros((e, p, 4, 6))
    bd[:, :, :, 0] = 0.5 * ny                       # θz - ω = θz - (v,x - u,y)/2
    bd[:, :, :, 1] = -0.5 * nx
    bd[:, :, :, 5] = n

    # MITC4 transverse shear: covariant strains at the tying points, interpolated to the
    # Gauss points, then to Cartesian components with J⁻¹ there.
    nt, dnt = shape_functions(TYING)
    jt = np.einsum("pia,eib->epab", dnt, xy)        # J at the tying points
    q = np.arange(TYING.shape[0])
    a = TYING_DIRECTION
    dx = jt[:, q, a, 0]                             # x,a and y,a along each tying direction (e, 4)
    dy = jt[:, q, a, 1]
    cov = np.zeros((e, 4, 4, 6))                    # (e, tying point, node, component)
    cov[:, :, :, 2] = dnt[q, :, a][None]            # w,a
    cov[:, :, :, 3] = -nt[None] * dy[:, :, None]    # -θx y,a
    cov[:, :, :, 4] = nt[None] * dx[:, :, None]     # θy x,a
    xi, eta = GAUSS[:, 0], GAUSS[:, 1]
    weights = np.zeros((p, 2, 4))                   # Gauss point, covariant component, tying point
    weights[:, 0, 0] = 0.5 * (1 + eta)
    weights[:, 0, 1] = 0.5 * (1 - eta)
    weights[:, 1, 2] = 0.5 * (1 + xi)
    weights[:, 1, 3] = 0.5 * (1 - xi)
    cov_g = np.einsum("pcq,eqik->epcik", weights, cov)
    bs = np.einsum("epbc,epcik->epbik", inv, cov_g)
    if triangle is not None and triangle.any():
        bs[triangle] = _triangle_shear(xy[triangle, :3])

    bm = bm.reshape(e, p, 3, 24)
    bb = bb.reshape(e, p, 3, 24)
    bs = bs.reshape(e, p, 2, 24)
    bd = bd.reshape(e, p, 24)
    c = np.array([[1.0, poisson, 0.0], [poisson, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - poisson)]])
    c = young / (1.0 - poisson ** 2) * c
    w = det                                          # unit Gauss weights
    k = np.einsum("ep,e,epai,ab,epbj->eij", w, t, bm, c, bm, optimize=True)
    k += np.einsum("ep,e,epai,ab,epbj->eij", w, t ** 3 / 12.0, bb, c, bb, optimize=True)
    ks = SHEAR_FACTOR * shear * t
    if triangle is not None and triangle.any():
        h2 = np.max(np.sum((xy[triangle][:, [1, 2, 0]] - xy[triangle][:, :3]) ** 2, axis=2), axis=1)
        ks = ks.copy()
        ks[triangle] *= t[triangle] ** 2 / (t[triangle] ** 2 + TRIANGLE_STABILISATION * h2)
    k += np.einsum("ep,e,epai,epaj->eij", w, ks, bs, bs, optimize=True)
    k += np.einsum("ep,e,epi,epj->eij", w, drilling * shear * t, bd, bd, optimize=True)
    return 0.5 * (k + np.transpose(k, (0, 2, 1)))


def _triangle_shear(xy: np.ndarray) -> np.ndarray:
    """MITC3 transverse shear rows (e, p, 2, 4, 6) at the Gauss points of the collapsed quad,
    for triangles with local node coordinates ``xy`` (e, 3, 2).

    Along each edge a → b (length L, tangent τ) the tangential shear ``γ·τ`` of the linear
    interpolation, taken at the edge midpoint, is ``g L = w_b - w_a + (x_b - x_a)·(β_a + β_b)/2``
    with ``β = (θy, -θx)``. The assumed field is the one linear field whose tangential component
    is constant along each edge and equal to these values (the lowest-order edge, or rotated
    Raviart-Thomas, space): ``γ̃ = Σ_edges g L (λ_a ∇λ_b - λ_b ∇λ_a)``, with λ the barycentric
    coordinates. It contains the constant shear fields, so a shear-free (Kirchhoff) motion
    whose edge-tangential shears vanish has no shear energy.
    """
    e = xy.shape[0]
    x, y = xy[..., 0], xy[..., 1]
    twice_area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    nxt, prv = [1, 2, 0], [2, 0, 1]
    grad = np.stack([y[:, nxt] - y[:, prv], x[:, prv] - x[:, nxt]], axis=2) / twice_area[:, None, None]
    n, _ = shape_functions(GAUSS)
    lam = np.column_stack([n[:, 0], n[:, 1], n[:, 2] + n[:, 3]])      # barycentric at the Gauss points
    out = np.zeros((e, GAUSS.shape[0], 2, 4, 6))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        dx, dy = x[:, b] - x[:, a], y[:, b] - y[:, a]
        row = np.zeros((e, 4, 6))                   # g L over the DOFs
        row[:, a, 2], row[:, b, 2] = -1.0, 1.0
        for node in (a, b):
            row[:, node, 4] = 0.5 * dx              # βx = θy
            row[:, node, 3] = -0.5 * dy             # βy = -θx
        whitney = lam[None, :, a, None] * grad[:, None, b, :] - lam[None, :, b, None] * grad[:, None, a, :]
        out += whitney[:, :, :, None, None] * row[:, None, None, :, :]
    return out


def local_consistent_mass(xy: np.ndarray, mass_per_area: np.ndarray, thickness: np.ndarray) -> np.ndarray:
    """Local consistent mass matrices (e, 24, 24) (kg, kg m²) of flat shells.

    ``mass_per_area`` (e,) is ρ t plus the non-structural mass (kg/m²); the rotary inertia per
    area of all three rotations is ``mass_per_area · t²/12``.
    """
    e = xy.shape[0]
    n, dn = shape_functions(GAUSS)
    _, det, _ = _jacobian(xy, dn)
    nn = np.einsum("ep,pi,pj->eij", det, n, n)       # ∫ N_i N_j dA (e, 4, 4)
    m = np.zeros((e, 4, 6, 4, 6))
    trans = mass_per_area[:, None, None] * nn
    rot = (mass_per_area * thickness ** 2 / 12.0)[:, None, None] * nn
    for c in range(3):
        m[:, :, c, :, c] = trans
        m[:, :, 3 + c, :, 3 + c] = rot
    return m.reshape(e, 24, 24)


def transformation(rotation: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``T`` (e, 24, 24), local DOFs of the flat element = T · global DOFs of its nodes.

    Per node, the global displacement and rotation are rotated to local axes (R) and carried
    from the node to its projection on the mean plane, a rigid link of length ``h`` along e3:
    ``u_p = u - h θy``, ``v_p = v + h θx`` (``θ × (-h e3)``).
    """
    e = rotation.shape[0]
    t = np.zeros((e, 4, 6, 4, 6))
    for i in range(4):
        link = np.zeros((e, 6, 6))
        link[:, np.arange(6), np.arange(6)] = 1.0
        link[:, 0, 4] = -offset[:, i]
        link[:, 1, 3] = offset[:, i]
        block = np.zeros((e, 6, 6))
        block[:, :3, :3] = rotation
        block[:, 3:, 3:] = rotation
        t[:, i, :, i, :] = link @ block
    return t.reshape(e, 24, 24)


def to_global(matrices: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """``Tᵀ k T`` for (e, 24, 24) local matrices and transformations."""
    return np.einsum("eki,ekl,elj->eij", transform, matrices, transform, optimize=True)
