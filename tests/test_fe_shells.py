"""ptcoupling.fe shells (MITC4 quads, MITC3 triangles) against closed forms independent of the code.

Kirchhoff plate theory (simply supported and clamped square plates, a cantilever strip in
cylindrical bending), linear elasticity (membrane and bending patch tests), rigid-body motions
written here, and exact scalings (rotation of the model, non-structural mass).
"""
import numpy as np
import pytest
import scipy.sparse.linalg as spla

import ptcoupling as ptc
from ptcoupling.fe import shells

TWO_PI = 2.0 * np.pi
E, NU, RHO = 210e9, 0.3, 7850.0
G = E / (2.0 * (1.0 + NU))
STEEL = ptc.fe.Material(E, NU, RHO)


def plate(n, a=1.0, b=1.0, t=0.01, nsm=0.0, material=STEEL, triangles=False, warp=0.0, nb=None, seed=0):
    """An a × b plate in the global x-y plane, n × nb quads (or each split into 2 triangles);
    node ids ``ids[i, j]`` at (i a/n, j b/nb). ``warp`` moves the interior nodes off the plane
    by that standard deviation (m)."""
    nb = n if nb is None else nb
    x, y = np.meshgrid(np.linspace(0.0, a, n + 1), np.linspace(0.0, b, nb + 1), indexing="ij")
    xyz = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    ids = np.arange(1, x.size + 1).reshape(n + 1, nb + 1)
    if warp:
        inner = np.zeros(ids.shape, dtype=bool)
        inner[1:-1, 1:-1] = True
        xyz[inner.ravel(), 2] = warp * np.random.default_rng(seed).standard_normal(inner.sum())
    quads = np.column_stack([ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()])
    if triangles:
        quads = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    frame = ptc.fe.Frame()
    frame.add_nodes(ids.ravel(), xyz)
    frame.add_shells(quads, t, material, nonstructural_mass=nsm)
    return frame, ids


def edges(ids):
    return np.unique(np.concatenate([ids[0], ids[-1], ids[:, 0], ids[:, -1]]))


def bending_stiffness(t):
    return E * t ** 3 / (12.0 * (1.0 - NU ** 2))


def kirchhoff_ss(m, n, a=1.0, b=1.0, t=0.01):
    """Simply supported rectangular Kirchhoff plate: (π/2)(m²/a² + n²/b²) sqrt(D/(ρt)) (Hz)."""
    return np.pi / 2.0 * (m ** 2 / a ** 2 + n ** 2 / b ** 2) * np.sqrt(bending_stiffness(t) / (RHO * t))


def out_of_plane(basis):
    """Frequencies of the modes of a flat x-y plate that move mostly along z (bending)."""
    phi = basis.shapes
    w = np.sum(phi[2::6] ** 2, axis=0)
    uv = np.sum(phi[0::6] ** 2 + phi[1::6] ** 2, axis=0)
    return basis.frequencies[w > uv]


def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b))


def random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def rigid_motions(xyz):
    """The six rigid-body motions (6 per node, global axes) of nodes at ``xyz``: columns T1..T3, R1..R3."""
    out = np.zeros((6 * len(xyz), 6))
    for node, (x, y, z) in enumerate(xyz):
        out[6 * node:6 * node + 3] = [[1, 0, 0, 0, z, -y], [0, 1, 0, -z, 0, x], [0, 0, 1, y, -x, 0]]
        out[6 * node + 3:6 * node + 6, 3:] = np.eye(3)
    return out


def static(frame, loads, prescribed=None):
    """Solve K u = f on the free DOFs with the fixed DOFs at ``prescribed`` (default 0)."""
    k, _, _ = frame.matrices()
    n = frame.n_dofs
    u = np.zeros(n) if prescribed is None else np.asarray(prescribed, dtype=float).copy()
    free, fixed = frame.free_dofs(), frame.fixed_dofs()
    kff = k[free][:, free].tocsc()
    rhs = loads[free] - k[free][:, fixed] @ u[fixed]
    u[free] = spla.spsolve(kff, rhs)
    return u, k


# ------------------------------------------------------------------------------------------
# plate bending frequencies
# ------------------------------------------------------------------------------------------
def simply_supported(n, t=0.01, triangles=False):
    frame, ids = plate(n, t=t, triangles=triangles)
    # w = 0 on the edges; in-plane restraints there only hold the membrane (uncoupled from
    # bending in a flat plate); the rotations stay free.
    frame.fix(edges(ids), (1, 2, 3))
    return frame


def test_simply_supported_plate_converges_to_kirchhoff():
    expected = [kirchhoff_ss(1, 1), kirchhoff_ss(1, 2), kirchhoff_ss(2, 1), kirchhoff_ss(2, 2)]
    errors = {}
    for n in (8, 16):
        got = out_of_plane(simply_supported(n).modes(count=24, dense=True))[:4]
        errors[n] = rel(got, expected)
    assert errors[16][0] < 5e-3, errors        # fundamental within 0.5 % on 16 × 16
    assert errors[16].max() < 2e-2, errors
    # Second-order convergence of the bilinear element: the error falls about four-fold.
    assert (errors[8] > 3.0 * errors[16]).all(), errors


def test_clamped_plate_fundamental():
    t = 0.01
    # Clamped square plate: ω a² sqrt(ρt/D) = 35.99 (Leissa, Vibration of plates, 1969).
    expected = 35.99 / (TWO_PI * 1.0 ** 2) * np.sqrt(bending_stiffness(t) / (RHO * t))
    err = []
    for n in (8, 16):
        frame, ids = plate(n, t=t)
        frame.fix(edges(ids))
        err.append(rel(out_of_plane(frame.modes(count=6, dense=True))[0], expected))
    assert err[1] < 1.5e-2, err
    assert err[0] > 3.0 * err[1], err


@pytest.mark.parametrize("triangles", [False, True], ids=["quads", "triangles"])
def test_thin_plate_does_not_lock(triangles):
    # a/t = 1000: a locking element would be orders of magnitude too stiff on these meshes.
    t = 1e-3
    expected = kirchhoff_ss(1, 1, t=t)
    err = [rel(out_of_plane(simply_supported(n, t=t, triangles=triangles).modes(count=12, dense=True))[0], expected)
           for n in (8, 16)]
    assert err[1] < (5e-3 if not triangles else 1e-2), err
    assert err[0] > 3.0 * err[1], err


def test_cantilever_strip_tip_deflection():
    # Cylindrical bending: the rotation about x (R1) is held at every node, which removes the
    # anticlastic curvature, so the strip is exactly a beam of bending stiffness D b (the wide-
    # plate value; the free strip would lie between D b and E I depending on b²/(L t)) and
    # shear stiffness k G t b. The solution is then uniform across the width.
    length, width, t, p_total = 1.0, 0.2, 0.01, 50.0
    n, nb = 20, 4
    frame, ids = plate(n, a=length, b=width, t=t, nb=nb)
    frame.fix(ids[0])
    frame.fix(ids.ravel(), (4,))
    loads = np.zeros(frame.n_dofs)
    # A uniform line load P/b along the tip edge, lumped consistently with the linear edges.
    share = np.full(nb + 1, 1.0 / nb)
    share[[0, -1]] = 0.5 / nb
    rows = 6 * frame.index(ids[-1]) + 2
    loads[rows] = p_total * share
    u, _ = static(frame, loads)
    tip = u[rows]
    d = bending_stiffness(t)
    expected = p_total * length ** 3 / (3.0 * d * width) + p_total * length / (5.0 / 6.0 * G * t * width)
    assert rel(tip.mean(), expected) < 2e-3, (tip.mean(), expected)
    assert np.ptp(tip) < 1e-10 * abs(tip.mean())


# ------------------------------------------------------------------------------------------
# patch tests
# ------------------------------------------------------------------------------------------
# The distorted five-element patch of a 0.24 × 0.12 rectangle (MacNeal & Harder's).
PATCH_XY = np.array([[0.0, 0.0], [0.24, 0.0], [0.24, 0.12], [0.0, 0.12],
                     [0.04, 0.02], [0.18, 0.03], [0.16, 0.08], [0.08, 0.08]])
PATCH_QUADS = np.array([[1, 2, 6, 5], [2, 3, 7, 6], [3, 4, 8, 7], [4, 1, 5, 8], [5, 6, 7, 8]])
PATCH_BOUNDARY = np.array([1, 2, 3, 4])
PATCH_INTERIOR = np.array([5, 6, 7, 8])


def patch(rotation=None, triangles=False, t=0.001):
    xyz = np.column_stack([PATCH_XY, np.zeros(8)])
    if rotation is not None:
        xyz = xyz @ rotation.T + np.array([0.5, -0.2, 1.1])
    frame = ptc.fe.Frame()
    frame.add_nodes(np.arange(1, 9), xyz)
    if triangles:           # each quad split in two, in both of the triangle forms
        frame.add_shells(PATCH_QUADS[:, [0, 1, 2]], t, STEEL)
        frame.add_shells(PATCH_QUADS[:, [0, 2, 3, 3]], t, STEEL)
    else:
        frame.add_shells(PATCH_QUADS, t, STEEL)
    return frame


@pytest.mark.parametrize("triangles", [False, True], ids=["quads", "triangles"])
@pytest.mark.parametrize("rotated", [False, True], ids=["plane", "rotated"])
def test_membrane_patch_test(rotated, triangles):
    q = random_rotation(7) if rotated else np.eye(3)
    t = 0.001
    frame = patch(q if rotated else None, triangles, t)
    # A linear in-plane field in the plate's own axes: u = a + B x (x, y local), θz its rotation.
    a = np.array([1e-4, -2e-4])
    b = np.array([[2e-4, 1.5e-4], [-0.5e-4, -1e-4]])
    omega = 0.5 * (b[1, 0] - b[0, 1])
    exact = np.zeros(frame.n_dofs)
    for node, (x, y) in enumerate(PATCH_XY):
        uv = a + b @ [x, y]
        exact[6 * node:6 * node + 3] = q @ [uv[0], uv[1], 0.0]
        exact[6 * node + 3:6 * node + 6] = q @ [0.0, 0.0, omega]
    # The field is prescribed at the boundary nodes (all six DOFs); the interior solves for all six.
    frame.fix(PATCH_BOUNDARY)
    u, k = static(frame, np.zeros(frame.n_dofs), exact)
    interior = 6 * (PATCH_INTERIOR - 1)[:, None]
    translations, rotations = (interior + np.arange(3)).ravel(), (interior + np.arange(3, 6)).ravel()
    assert np.abs(u[translations] - exact[translations]).max() < 1e-10 * np.abs(exact[translations]).max()
    # The drilling rotation is held only by the drilling penalty, DRILLING times softer than
    # the membrane: its round-off is larger by that ratio.
    assert np.abs(u[rotations] - exact[rotations]).max() < 1e-10 / shells.DRILLING * abs(omega)
    # Constant stress σ = C ε: the boundary reactions are the consistent edge loads t σ n L / 2.
    eps = np.array([b[0, 0], b[1, 1], b[0, 1] + b[1, 0]])
    c = E / (1 - NU ** 2) * np.array([[1, NU, 0], [NU, 1, 0], [0, 0, (1 - NU) / 2]])
    sx, sy, sxy = c @ eps
    sigma = np.array([[sx, sxy], [sxy, sy]])
    reactions = np.zeros((4, 2))
    for i in range(4):
        j = (i + 1) % 4
        d = PATCH_XY[j] - PATCH_XY[i]
        normal = np.array([d[1], -d[0]])                 # outward, counter-clockwise boundary, times length
        reactions[[i, j]] += 0.5 * t * sigma @ normal
    f = k @ u
    got = np.array([(q.T @ f[6 * i:6 * i + 3])[:2] for i in range(4)])
    assert np.abs(got - reactions).max() < 1e-9 * np.abs(reactions).max()
    moments = np.array([f[6 * i + 3:6 * i + 6] for i in range(4)])
    assert np.abs(moments).max() < 1e-9 * np.abs(reactions).max() * 0.24


@pytest.mark.parametrize("triangles", [False, True], ids=["quads", "triangles"])
def test_bending_patch_test(triangles):
    # A constant-curvature Kirchhoff field w = (kx x² + ky y² + kxy x y)/2 with θx = w,y,
    # θy = -w,x has no transverse shear: the interior must recover it exactly.
    frame = patch(triangles=triangles)
    kx, ky, kxy = 1e-3, -2e-3, 1.5e-3
    exact = np.zeros(frame.n_dofs)
    for node, (x, y) in enumerate(PATCH_XY):
        w = 0.5 * (kx * x * x + ky * y * y + kxy * x * y)
        exact[6 * node + 2] = w
        exact[6 * node + 3] = ky * y + 0.5 * kxy * x
        exact[6 * node + 4] = -(kx * x + 0.5 * kxy * y)
    frame.fix(PATCH_BOUNDARY)
    u, _ = static(frame, np.zeros(frame.n_dofs), exact)
    interior = (6 * (PATCH_INTERIOR - 1)[:, None] + np.arange(6)).ravel()
    assert np.abs(u[interior] - exact[interior]).max() < 1e-10 * np.abs(exact).max()


# ------------------------------------------------------------------------------------------
# rigid-body modes, rotation invariance
# ------------------------------------------------------------------------------------------
def assert_six_rigid_body_modes(frame, basis):
    f = basis.frequencies
    assert np.all(f[:6] == 0.0), f[:8]
    k, _, _ = frame.matrices()
    rigid = rigid_motions(frame.coordinates)
    # K annihilates the rigid motions to round-off of its own entries.
    assert np.abs(k @ rigid).max() < 1e-10 * abs(k).max() * np.abs(rigid).max()


@pytest.mark.parametrize("triangles", [False, True], ids=["quads", "triangles"])
def test_free_plate_six_rigid_body_modes(triangles):
    t = 0.01
    frame, _ = plate(10, t=t, triangles=triangles)
    basis = frame.modes(count=10, dense=True)
    assert_six_rigid_body_modes(frame, basis)
    # First elastic mode of the free square plate (twisting): ω a² sqrt(ρt/D) = 13.468 for
    # ν = 0.3 (Leissa, Vibration of plates, 1969).
    expected = 13.468 / TWO_PI * np.sqrt(bending_stiffness(t) / (RHO * t))
    assert rel(basis.frequencies[6], expected) < 2e-2, (basis.frequencies[6], expected)


def test_free_warped_rotated_plate_six_rigid_body_modes():
    q = random_rotation(11)
    frame, ids = plate(8, t=0.01, warp=0.004)
    moved = ptc.fe.Frame()
    moved.add_nodes(ids.ravel(), frame.coordinates @ q.T + np.array([2.0, -1.0, 0.5]))
    quads = np.column_stack([ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()])
    moved.add_shells(quads, 0.01, STEEL)
    basis = moved.modes(count=8, dense=True)
    assert_six_rigid_body_modes(moved, basis)
    flat = plate(8, t=0.01)[0].modes(count=8, dense=True)
    # The small warp changes the first elastic mode only slightly (it stiffens a little).
    assert rel(basis.frequencies[6], flat.frequencies[6]) < 5e-2


def test_rotated_and_translated_model_same_frequencies_and_rotated_matrices():
    q = random_rotation(3)
    # Thick enough (a/t = 40) that the dense eigensolution's round-off, which grows with the
    # ratio of membrane to bending stiffness, stays below the tolerance.
    t = 0.02
    aligned, ids = plate(6, a=0.8, b=0.5, t=t, warp=0.002, nb=4)
    quads = np.column_stack([ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()])
    # Reverse the node order of half the elements: the element orients itself.
    quads[::2] = quads[::2, ::-1]
    rotated = ptc.fe.Frame()
    rotated.add_nodes(ids.ravel(), aligned.coordinates @ q.T + np.array([0.3, -1.2, 0.7]))
    rotated.add_shells(quads, t, STEEL)
    for frame in (aligned, rotated):
        frame.fix(ids[0])
    b0 = aligned.modes(count=20, dense=True)
    b1 = rotated.modes(count=20, dense=True)
    np.testing.assert_allclose(b1.frequencies, b0.frequencies, rtol=1e-10)
    # K_rot = G K Gᵀ with G = blockdiag(Q) per 3 DOF (u_rot = Q u_al); the same for M.
    gmat = np.kron(np.eye(aligned.n_dofs // 3), q)
    for a, b in zip(aligned.matrices()[:2], rotated.matrices()[:2]):
        a, b = a.toarray(), b.toarray()
        assert np.abs(b - gmat @ a @ gmat.T).max() < 1e-12 * np.abs(a).max()


# ------------------------------------------------------------------------------------------
# mass
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("triangles", [False, True], ids=["quads", "triangles"])
def test_total_mass_and_centre(triangles):
    a, b, t, nsm = 1.2, 0.7, 0.004, 3.5
    frame, _ = plate(5, a=a, b=b, t=t, nsm=nsm, triangles=triangles, nb=3)
    mass, centre = frame.total_mass()
    assert mass == pytest.approx((RHO * t + nsm) * a * b, rel=1e-13)
    np.testing.assert_allclose(centre, [a / 2, b / 2, 0.0], atol=1e-13)
    m = frame.matrices()[1].toarray()
    assert np.linalg.eigvalsh(m).min() > 0.0          # positive definite on shell-only nodes


def test_nonstructural_mass_scales_frequencies():
    t, nsm = 0.02, 40.0
    frame0, ids = plate(6, t=t)
    frame1, _ = plate(6, t=t, nsm=nsm)
    for frame in (frame0, frame1):
        frame.fix(edges(ids), (1, 2, 3))
    f0 = frame0.modes(count=15, dense=True).frequencies
    f1 = frame1.modes(count=15, dense=True).frequencies
    np.testing.assert_allclose(f1, f0 * np.sqrt(RHO * t / (RHO * t + nsm)), rtol=1e-10)
    # A massless material with only the non-structural mass: the same as a density of nsm/t.
    frame2, _ = plate(6, t=t, nsm=RHO * t, material=ptc.fe.Material(E, NU, 0.0))
    frame2.fix(edges(ids), (1, 2, 3))
    np.testing.assert_allclose(frame2.modes(count=15, dense=True).frequencies, f0, rtol=1e-10)


# ------------------------------------------------------------------------------------------
# shells with beams
# ------------------------------------------------------------------------------------------
def stiffened_plate():
    frame, ids = plate(8, a=1.0, b=0.6, t=0.003, nb=5)
    section = ptc.fe.BeamSection.rectangular_tube(0.03, 0.04, 0.002)
    # A tube along the edge y = 0, its local z along global z (normal to the plate).
    frame.add_beams(np.column_stack([ids[:-1, 0], ids[1:, 0]]), section, STEEL, orientation=(0.0, 0.0, 1.0))
    return frame, ids, section


def test_stiffened_plate_free_modes_and_counts():
    frame, ids, section = stiffened_plate()
    assert frame.n_shells == 40 and frame.n_beams == 8 and frame.n_elements == 48
    assert "40 shells" in repr(frame)
    basis = frame.modes(count=16, dense=True)
    assert_six_rigid_body_modes(frame, basis)
    assert basis.frequencies[6] > 1.0
    mass, _ = frame.total_mass()
    assert mass == pytest.approx(RHO * 0.003 * 0.6 + RHO * section.area * 1.0, rel=1e-13)


def test_drilling_stiffness_barely_matters(monkeypatch):
    # The drilling penalty is fictitious: scaling it by 10 either way moves the elastic modes
    # of a plate with an edge beam (which couples the plate's drilling rotation to the beam's
    # in-plane bending) very little, and a flat plate's bending modes not at all.
    frame, _, _ = stiffened_plate()
    ref = frame.modes(count=16, dense=True).frequencies[6:]

    def flat_bending_block():
        # The (T3, R1, R2) block of a flat x-y plate, and its coupling to (T1, T2, R3).
        k = plate(6, t=0.003)[0].matrices()[0].toarray()
        bending = np.zeros(k.shape[0], dtype=bool)
        for c in (2, 3, 4):
            bending[c::6] = True
        return k[np.ix_(bending, bending)], k[np.ix_(bending, ~bending)]

    flat, coupling = flat_bending_block()
    assert np.abs(coupling).max() < 1e-12 * np.abs(flat).max()
    for scale in (0.1, 10.0):
        monkeypatch.setattr(shells, "DRILLING", shells.DRILLING * scale)
        got = frame.modes(count=16, dense=True).frequencies[6:]
        assert rel(got, ref).max() < 1e-6, (scale, rel(got, ref))
        flat_got, coupling_got = flat_bending_block()
        assert np.abs(flat_got - flat).max() <= 1e-15 * np.abs(flat).max()
        assert np.abs(coupling_got).max() < 1e-12 * np.abs(flat).max()
        monkeypatch.undo()


# ------------------------------------------------------------------------------------------
# input errors
# ------------------------------------------------------------------------------------------
def square_frame():
    frame = ptc.fe.Frame()
    frame.add_nodes([1, 2, 3, 4, 5], [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]])
    return frame


@pytest.mark.parametrize("quads, match", [
    ([[1, 2, 3, 4, 5]], "quads: expected shape"),
    ([[1, 2]], "quads: expected shape"),
    ([[[1, 2, 3, 4]]], "quads: expected shape"),
    ([[1.5, 2, 3, 4]], "quads"),
    ([[1, 2, 3, 99]], "quads: node 99"),
    ([[1, 2, 2, 4]], "quads: element 0 .* repeats node 2"),
    ([[1, 1, 3, 4]], "quads: element 0 .* repeats node 1"),
    ([[1, 2, 3, 1]], "quads: element 0 .* repeats node 1"),
    ([[1, 2, 5]], "quads: element 0 \\(1-2-5-5\\) has zero area"),
    ([[1, 2, 3, 4], [1, 2, 4, 3]], "quads: element 1 \\(1-2-4-3\\) has zero area"),     # a bow-tie
])
def test_bad_quads(quads, match):
    frame = square_frame()
    with pytest.raises(ptc.InputError, match=match):
        frame.add_shells(quads, 0.01, STEEL)
    assert frame.n_shells == 0


def test_concave_and_warped_elements_named():
    frame = ptc.fe.Frame()
    frame.add_nodes([1, 2, 3, 4, 5, 6, 7, 8], [[0, 0, 0], [1, 0, 0], [0.3, 0.3, 0], [0, 1, 0],
                                               [2, 0, 0], [3, 0, 0], [3, 1, 1.0], [2, 1, 0]])
    with pytest.raises(ptc.InputError, match="quads: element 0 \\(1-2-3-4\\) is concave .* node 3"):
        frame.add_shells([[1, 2, 3, 4]], 0.01, STEEL)
    with pytest.raises(ptc.InputError, match="quads: element 1 \\(5-6-7-8\\) is warped"):
        frame.add_shells([[2, 5, 8, 3], [5, 6, 7, 8]], 0.01, STEEL)


@pytest.mark.parametrize("thickness, match", [
    (0.0, "thickness: expected values > 0"),
    (-0.01, "thickness"),
    ([0.01, 0.02], "thickness: expected a scalar or shape \\(1,\\)"),
    (np.nan, "thickness"),
    ("0.01", "thickness"),
])
def test_bad_thickness(thickness, match):
    with pytest.raises(ptc.InputError, match=match):
        square_frame().add_shells([[1, 2, 3, 4]], thickness, STEEL)


def test_bad_material_and_nonstructural_mass():
    frame = square_frame()
    with pytest.raises(ptc.InputError, match="material: expected a ptcoupling.fe.Material"):
        frame.add_shells([[1, 2, 3, 4]], 0.01, ptc.fe.BeamSection(1e-4, 1e-9, 1e-9, 1e-9))
    with pytest.raises(ptc.InputError, match="nonstructural_mass: expected values >= 0"):
        frame.add_shells([[1, 2, 3, 4]], 0.01, STEEL, nonstructural_mass=-1.0)
    with pytest.raises(ptc.InputError, match="nonstructural_mass: expected a scalar"):
        frame.add_shells([[1, 2, 3, 4]], 0.01, STEEL, nonstructural_mass=[1.0, 2.0])
    assert frame.n_shells == 0


def test_triangle_forms_agree_and_per_element_thickness():
    a, b = square_frame(), square_frame()
    a.add_shells([[1, 2, 3], [1, 3, 4]], [0.01, 0.02], STEEL)
    b.add_shells([[1, 2, 3, 3], [1, 3, 4, 4]], [0.01, 0.02], STEEL)
    for x, y in zip(a.matrices()[:2], b.matrices()[:2]):
        assert abs(x - y).max() == 0.0
    assert a.n_shells == 2


def stiffened_panel():
    """A 2 m × 1 m grid of steel tubes (0.5 m bays) carrying 1 mm panels meshed at 0.1 m, on
    corner springs: the grid's own modes and, above them, local modes of the panels."""
    nx, ny = 20, 10
    x, y = np.meshgrid(np.linspace(0, 2, nx + 1), np.linspace(0, 1, ny + 1), indexing="ij")
    ids = np.arange(1, x.size + 1).reshape(nx + 1, ny + 1)
    xyz = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    tube = ptc.fe.BeamSection.rectangular_tube(0.04, 0.06, 0.003)
    pairs = [(ids[i, j], ids[i, j + 1]) for i in range(0, nx + 1, 5) for j in range(ny)]
    pairs += [(ids[i, j], ids[i + 1, j]) for j in range(0, ny + 1, 5) for i in range(nx)]
    quads = np.column_stack([ids[:-1, :-1].ravel(), ids[1:, :-1].ravel(), ids[1:, 1:].ravel(), ids[:-1, 1:].ravel()])
    frames = []
    for with_panels in (True, False):
        frame = ptc.fe.Frame()
        frame.add_nodes(ids.ravel(), xyz)
        frame.add_beams(pairs, tube, STEEL)
        if with_panels:
            frame.add_shells(quads, 0.001, STEEL)
        for c in (ids[0, 0], ids[0, -1], ids[-1, 0], ids[-1, -1]):
            frame.add_spring(int(c), [1e5, 1e5, 1e5])
        frames.append(frame)
    return frames[0], frames[1], np.unique(np.array(pairs))


def test_frame_energy_separates_the_body_modes_from_the_panel_modes():
    frame, bare, beam_nodes = stiffened_panel()
    basis = frame.modes(max_frequency=120.0)
    # The share of kinetic energy in the frame, from a model assembled without the panels.
    free = frame.free_dofs()
    m_beams = bare.matrices()[1][free][:, free]
    phi = basis.shapes[free]
    np.testing.assert_allclose(basis.frame_energy, np.einsum("ik,ik->k", phi, m_beams @ phi), atol=1e-12)
    np.testing.assert_array_equal(frame.matrices(include_shells=False)[1].toarray(), bare.matrices()[1].toarray())
    body = basis.frame_energy > 0.5
    assert 5 <= body.sum() < basis.n_modes - 10
    assert basis.frame_energy[body].min() > 0.7 and basis.frame_energy[~body].max() < 0.2
    kept = basis.select(criterion="global", count=int(body.sum()))
    np.testing.assert_array_equal(kept.kept_modes, np.flatnonzero(body))
    np.testing.assert_array_equal(kept.frame_energy, basis.frame_energy[body])
    # What it dropped are panel modes: their vertical motion on the frame's nodes is small.
    on_frame = np.isin(basis.node_ids, beam_nodes)
    w = basis.shapes[2::6]
    ratio = np.abs(w[on_frame]).max(axis=0) / np.abs(w).max(axis=0)
    assert ratio[~body].max() < 0.15
    threshold = basis.select(criterion="global", threshold=0.5)
    np.testing.assert_array_equal(threshold.kept_modes, kept.kept_modes)
    # A frame without shells: every mode is the frame's, nothing is recorded.
    beam = ptc.fe.Frame()
    beam.add_nodes([1, 2, 3], [[0, 0, 0], [0.5, 0, 0], [1, 0, 0]])
    beam.add_beams([[1, 2], [2, 3]], ptc.fe.BeamSection(1e-4, 1e-9, 1e-9, 2e-9), STEEL)
    beam.fix(1)
    assert beam.modes(count=4).frame_energy is None
    with pytest.raises(ptc.InputError, match="criterion: 'global'"):
        beam.modes(count=4).select(criterion="global", count=2)
    with pytest.raises(ptc.InputError, match="criterion"):
        basis.select(criterion="local", count=3)
    with pytest.raises(ptc.InputError, match="criterion: 'global'"):
        ptc.ModalBasis(np.eye(12)[:, :2], [1.0, 2.0]).select(criterion="global", count=1)
