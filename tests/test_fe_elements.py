"""ptcoupling.fe elements, assembly and modes against closed forms (independent of the code).

Euler-Bernoulli beam theory (natural frequencies of cantilever and free-free beams, static tip
deflections), rods in axial and torsional vibration, lumped mass-spring systems, and dense
numpy algebra written here (Φᵀ M Φ, Φᵀ K Φ, Φᵀ C Φ, rigid-body motions, rotations).
"""
import numpy as np
import pytest
import scipy.linalg as la

import ptcoupling as ptc

TWO_PI = 2.0 * np.pi


E, NU, RHO = 210e9, 0.3, 7850.0
G = E / (2.0 * (1.0 + NU))
A, IY, IZ, J = 1.0e-4, 2.0e-9, 1.0e-9, 1.5e-9     # iy != iz: the two bending planes differ
L = 1.0

CANTILEVER_BL = [1.87510407, 4.69409113, 7.85475744, 10.99554073]
FREE_FREE_BL = [4.73004074, 7.85320462, 10.99560784, 14.13716549]


def bending_frequency(beta_l, inertia, length=L, area=A):
    return beta_l ** 2 / (TWO_PI * length ** 2) * np.sqrt(E * inertia / (RHO * area))


def straight_beam(n_el=40, length=L, rotation=None, orientation=(0.0, 0.0, 1.0), fixed=True,
                  section=None):
    """A straight beam along global x (or along rotation @ x), node ids 1..n_el+1."""
    n = n_el + 1
    xyz = np.column_stack([np.linspace(0.0, length, n), np.zeros(n), np.zeros(n)])
    orient = np.asarray(orientation, dtype=float)
    if rotation is not None:
        xyz = xyz @ rotation.T + np.array([0.3, -1.2, 0.7])
        orient = rotation @ orient
    frame = ptc.fe.Frame()
    frame.add_nodes(np.arange(1, n + 1), xyz)
    frame.add_beams(np.column_stack([np.arange(1, n), np.arange(2, n + 1)]),
                    section or ptc.fe.BeamSection(A, IY, IZ, J), ptc.fe.Material(E, NU, RHO),
                    orientation=orient)
    if fixed:
        frame.fix(1)
    return frame


def random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def families(basis):
    """Classify the modes of a beam along global x: 0 axial (T1), 1 y-bending (T2), 2 z-bending (T3), 3 torsion (R1)."""
    phi = basis.shapes
    energy = np.stack([np.sum(phi[c::6] ** 2, axis=0) for c in range(4)])
    # Torsion has no translation at all; rotations are in rad, translations in m: compare within kind.
    trans = energy[:3].max(axis=0)
    fam = np.where(trans > 1e-12 * energy[3], np.argmax(energy[:3], axis=0), 3)
    return {k: basis.frequencies[fam == k] for k in range(4)}


def rel(a, b):
    return np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b))


# ------------------------------------------------------------------------------------------
# natural frequencies
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cantilever_dense():
    frame = straight_beam()
    return frame, frame.modes(count=frame.free_dofs().size, dense=True)


def test_cantilever_bending_both_planes(cantilever_dense):
    _, basis = cantilever_dense
    fam = families(basis)
    # iz resists deflection along local y (= global y here), iy along local z (= global z).
    for key, inertia in ((1, IZ), (2, IY)):
        expected = [bending_frequency(bl, inertia) for bl in CANTILEVER_BL]
        got = fam[key][:4]
        assert rel(got, expected).max() < 5e-3, (key, got, expected)
    # The two families are distinct (iy = 2 iz): their ratio is sqrt(2).
    np.testing.assert_allclose(fam[2][:4] / fam[1][:4], np.sqrt(IY / IZ), rtol=1e-6)


def test_cantilever_axial_and_torsion(cantilever_dense):
    _, basis = cantilever_dense
    fam = families(basis)
    r = np.arange(1, 3)
    axial = (2 * r - 1) / (4 * L) * np.sqrt(E / RHO)
    torsion = (2 * r - 1) / (4 * L) * np.sqrt(G * J / (RHO * (IY + IZ)))
    assert rel(fam[0][:2], axial).max() < 5e-3
    assert rel(fam[3][:2], torsion).max() < 5e-3


def test_orientation_vector_selects_local_z():
    # Orientation (0, 1, 0): local z = global y, so iy now resists deflection along global y.
    basis = straight_beam(n_el=20, orientation=(0.0, 1.0, 0.0)).modes(count=8)
    fam = families(basis)
    assert rel(fam[1][:2], [bending_frequency(bl, IY) for bl in CANTILEVER_BL[:2]]).max() < 5e-3
    assert rel(fam[2][:2], [bending_frequency(bl, IZ) for bl in CANTILEVER_BL[:2]]).max() < 5e-3


def test_free_free_beam():
    frame = straight_beam(fixed=False)
    basis = frame.modes(count=16, dense=True)
    f = basis.frequencies
    assert np.all(f[:6] == 0.0)               # clamped to exactly zero
    assert f[6] > 1.0
    fam = families(basis)
    for key, inertia in ((1, IZ), (2, IY)):
        elastic = fam[key][fam[key] > 0][:4]
        expected = [bending_frequency(bl, inertia) for bl in FREE_FREE_BL]
        assert rel(elastic, expected).max() < 5e-3, (key, elastic, expected)

    # The rigid-body modes: M-orthonormal, stress-free, and spanning the six rigid motions.
    k, m, _ = frame.matrices()
    k, m = k.toarray(), m.toarray()
    phi_r = basis.shapes[:, :6]
    np.testing.assert_allclose(phi_r.T @ m @ phi_r, np.eye(6), atol=1e-10)
    assert np.abs(k @ phi_r).max() < 1e-8 * np.abs(k).max() * np.abs(phi_r).max()
    xyz = frame.coordinates
    rigid = np.zeros((frame.n_dofs, 6))
    for node, (x, y, z) in enumerate(xyz):
        t = np.array([[1, 0, 0, 0, z, -y], [0, 1, 0, -z, 0, x], [0, 0, 1, y, -x, 0]], dtype=float)
        rigid[6 * node:6 * node + 3] = t
        rigid[6 * node + 3:6 * node + 6, 3:] = np.eye(3)
    residue = rigid - phi_r @ (phi_r.T @ m @ rigid)
    # In the M-norm, relative to each rigid motion; round-off bound of the subspace angle:
    # eps·(‖K‖₁/‖M‖₁) / (gap to the first elastic eigenvalue).
    angle = np.sqrt(np.diag(residue.T @ m @ residue) / np.diag(rigid.T @ m @ rigid))
    bound = np.finfo(float).eps * (np.abs(k).sum(0).max() / np.abs(m).sum(0).max()) / (TWO_PI * f[6]) ** 2
    assert angle.max() < 100 * bound, (angle, bound)


def test_free_free_lanczos_matches_dense():
    frame = straight_beam(fixed=False)
    dense = frame.modes(count=14, dense=True)
    lanczos = frame.modes(count=14, dense=False)
    np.testing.assert_array_equal(lanczos.frequencies[:6], 0.0)
    np.testing.assert_allclose(lanczos.frequencies[6:], dense.frequencies[6:], rtol=1e-9)


# A rigid-body cut-off scaled on ‖K‖/‖M‖ once zeroed these genuine elastic modes.
def test_slender_cantilever_first_mode_not_clamped():
    # 10 m long, 40 elements: f1 = 0.0915 Hz, an ordinary elastic mode (‖K‖₁/‖M‖₁ ~ 1.7e9, tol ~ 1.7).
    basis = straight_beam(n_el=40, length=10.0).modes(count=4)
    fam = families(basis)
    assert rel(fam[1][0], bending_frequency(CANTILEVER_BL[0], IZ, length=10.0)) < 5e-3
    assert rel(fam[2][0], bending_frequency(CANTILEVER_BL[0], IY, length=10.0)) < 5e-3


def test_fine_free_free_mesh_first_elastic_mode_not_clamped():
    # 1 m in 400 elements (2.5 mm): 6 rigid-body modes, then 58.24 Hz (β L = 4.730, iz).
    basis = straight_beam(n_el=400, fixed=False).modes(count=8, dense=False)
    assert np.all(basis.frequencies[:6] == 0.0)
    assert rel(basis.frequencies[6], bending_frequency(FREE_FREE_BL[0], IZ)) < 5e-3


# ------------------------------------------------------------------------------------------
# orthogonality, dense vs Lanczos
# ------------------------------------------------------------------------------------------
def test_modes_orthonormal_dense_and_lanczos():
    frame = straight_beam(n_el=30)
    frame.add_mass(31, 0.4, inertia=[[1e-3, 2e-4, 0.0], [2e-4, 2e-3, 1e-4], [0.0, 1e-4, 1.5e-3]])
    k, m, _ = frame.matrices()
    k, m = k.toarray(), m.toarray()
    dense = frame.modes(count=12, dense=True)
    lanczos = frame.modes(count=12, dense=False)
    for basis in (dense, lanczos):
        phi = basis.shapes
        lam = (TWO_PI * basis.frequencies) ** 2
        # Round-off, normwise: |φ_iᵀ K φ_j − λ_i δ_ij| <= c·eps·‖K‖₂‖φ_i‖‖φ_j‖ (the same for M).
        eps = np.finfo(float).eps
        scale = np.outer(np.linalg.norm(phi, axis=0), np.linalg.norm(phi, axis=0))
        assert (np.abs(phi.T @ m @ phi - np.eye(12)) <= 100 * eps * np.linalg.norm(m, 2) * scale).all()
        assert (np.abs(phi.T @ k @ phi - np.diag(lam)) <= 100 * eps * np.linalg.norm(k, 2) * scale).all()
        assert basis.residuals.shape == (12,) and basis.residuals.max() < 1e-10
        # Supported rows are zero.
        assert np.all(phi[frame.fixed_dofs()] == 0.0)
    # Eigenvalues agree to the dense solver's round-off, |Δλ_i| <= c·eps·‖K‖₂‖φ_i‖² (K/M spans 1e11 here).
    lam_d, lam_l = (TWO_PI * dense.frequencies) ** 2, (TWO_PI * lanczos.frequencies) ** 2
    bound = 100 * np.finfo(float).eps * np.linalg.norm(k, 2) * np.linalg.norm(dense.shapes, axis=0) ** 2
    assert (np.abs(lam_d - lam_l) <= bound).all()
    np.testing.assert_allclose(lanczos.frequencies, dense.frequencies, rtol=1e-8)
    # Same shapes up to sign (the spectrum is simple).
    overlap = np.abs(np.diag(dense.shapes.T @ m @ lanczos.shapes))
    np.testing.assert_allclose(overlap, 1.0, atol=1e-8)
    # The dense eigensolution of the free-free-removed problem written here.
    free = frame.free_dofs()
    lam_ref = la.eigh(k[np.ix_(free, free)], m[np.ix_(free, free)], eigvals_only=True)[:12]
    assert (np.abs(lam_d - lam_ref) <= bound).all()


def test_max_frequency_selection():
    frame = straight_beam(n_el=20)
    full = frame.modes(count=frame.free_dofs().size, dense=True)
    for dense in (True, False):
        b = frame.modes(max_frequency=800.0, dense=dense)
        expected = full.frequencies[full.frequencies <= 800.0]
        np.testing.assert_allclose(b.frequencies, expected, rtol=1e-9)
        b = frame.modes(count=3, max_frequency=800.0, dense=dense)
        np.testing.assert_allclose(b.frequencies, full.frequencies[:3], rtol=1e-9)


# ------------------------------------------------------------------------------------------
# mass
# ------------------------------------------------------------------------------------------
def test_total_mass_and_cg():
    frame = ptc.fe.Frame()
    xyz = np.array([[0, 0, 0], [1.2, 0, 0], [1.2, 0.8, 0.1], [0.0, 0.5, 0.6]], dtype=float)
    frame.add_nodes([10, 20, 30, 40], xyz)
    s1 = ptc.fe.BeamSection(2e-4, 1e-8, 2e-8, 3e-8)
    s2 = ptc.fe.BeamSection.rectangular_tube(0.05, 0.08, 0.003, nonstructural_mass=1.5)
    steel, alu = ptc.fe.Material(E, NU, RHO), ptc.fe.Material(70e9, 0.33, 2700.0)
    frame.add_beams([[10, 20], [20, 30]], s1, steel)
    frame.add_beams([[30, 40], [40, 10]], s2, alu, orientation=(1.0, 0.0, 0.0))
    frame.add_mass(30, 12.0, inertia=np.diag([0.1, 0.2, 0.3]))
    frame.add_mass(40, 3.0)

    # By hand: each uniform beam has its mass at its midpoint.
    pieces = []
    for (a, b), mpl in (((0, 1), 2e-4 * RHO), ((1, 2), 2e-4 * RHO),
                        ((2, 3), s2.area * 2700.0 + 1.5), ((3, 0), s2.area * 2700.0 + 1.5)):
        length = np.linalg.norm(xyz[b] - xyz[a])
        pieces.append((mpl * length, 0.5 * (xyz[a] + xyz[b])))
    pieces += [(12.0, xyz[2]), (3.0, xyz[3])]
    total = sum(p[0] for p in pieces)
    cg = sum(p[0] * p[1] for p in pieces) / total
    got_total, got_cg = frame.total_mass()
    assert got_total == pytest.approx(total, rel=1e-13)
    np.testing.assert_allclose(got_cg, cg, rtol=1e-12, atol=1e-14)

    # The mass matrix carries m under every rigid translation: u_aᵀ M u_a = total.
    _, m, _ = frame.matrices()
    for a in range(3):
        u = np.zeros(frame.n_dofs)
        u[a::6] = 1.0
        assert u @ (m @ u) == pytest.approx(total, rel=1e-13)


def test_rectangular_tube_section():
    b, h, t = 0.06, 0.1, 0.004
    s = ptc.fe.BeamSection.rectangular_tube(b, h, t)
    bm, hm = b - t, h - t
    assert s.area == pytest.approx(2 * t * (bm + hm), rel=1e-14)
    # Thin wall: webs (length hm) and flanges (length bm) at ±hm/2.
    assert s.iy == pytest.approx(2 * (t * hm ** 3 / 12) + 2 * (bm * t) * (hm / 2) ** 2, rel=1e-14)
    assert s.iz == pytest.approx(2 * (t * bm ** 3 / 12) + 2 * (hm * t) * (bm / 2) ** 2, rel=1e-14)
    # Bredt: J = 4 A_m² t / perimeter.
    assert s.j == pytest.approx(4 * (bm * hm) ** 2 * t / (2 * (bm + hm)), rel=1e-14)


# ------------------------------------------------------------------------------------------
# static stiffness
# ------------------------------------------------------------------------------------------
def static_tip(frame, n_tip, load):
    k, _, _ = frame.matrices()
    free = frame.free_dofs()
    f = np.zeros(frame.n_dofs)
    f[6 * (n_tip - 1):6 * n_tip] = load
    u = np.zeros(frame.n_dofs)
    u[free] = np.linalg.solve(k.toarray()[np.ix_(free, free)], f[free])
    return u[6 * (n_tip - 1):6 * n_tip]


@pytest.mark.parametrize("n_el", [1, 7])
def test_cantilever_static_tip(n_el):
    frame = straight_beam(n_el=n_el)
    tip = n_el + 1
    P, T = 250.0, 12.0
    # Along y: bending about z (iz); θz = +P L² / (2 E Iz).
    u = static_tip(frame, tip, [0, P, 0, 0, 0, 0])
    np.testing.assert_allclose(u[[1, 5]], [P * L ** 3 / (3 * E * IZ), P * L ** 2 / (2 * E * IZ)], rtol=1e-10)
    assert np.abs(u[[0, 2, 3, 4]]).max() < 1e-12 * abs(u[1])
    # Along z: bending about y (iy); θy = -P L² / (2 E Iy).
    u = static_tip(frame, tip, [0, 0, P, 0, 0, 0])
    np.testing.assert_allclose(u[[2, 4]], [P * L ** 3 / (3 * E * IY), -P * L ** 2 / (2 * E * IY)], rtol=1e-10)
    # Axial and torsion.
    u = static_tip(frame, tip, [P, 0, 0, 0, 0, 0])
    assert u[0] == pytest.approx(P * L / (E * A), rel=1e-10)
    u = static_tip(frame, tip, [0, 0, 0, T, 0, 0])
    assert u[3] == pytest.approx(T * L / (G * J), rel=1e-10)
    # A tip moment about z: v = M L² / (2 E Iz), θz = M L / (E Iz).
    u = static_tip(frame, tip, [0, 0, 0, 0, 0, T])
    np.testing.assert_allclose(u[[1, 5]], [T * L ** 2 / (2 * E * IZ), T * L / (E * IZ)], rtol=1e-10)


# ------------------------------------------------------------------------------------------
# rotation invariance
# ------------------------------------------------------------------------------------------
def test_rotated_beam_same_frequencies_and_rotated_matrices():
    q = random_rotation(3)
    aligned = straight_beam(n_el=12)
    # The orientation vector has an axial part (removed by the element) and is not unit length.
    rotated = straight_beam(n_el=12, rotation=q, orientation=(0.9, 0.0, 2.5))
    ref_orient = straight_beam(n_el=12, orientation=(0.0, 0.0, 1.0))
    b0 = aligned.modes(count=20)
    b1 = rotated.modes(count=20)
    np.testing.assert_allclose(b1.frequencies, b0.frequencies, rtol=1e-9)
    np.testing.assert_allclose(ref_orient.modes(count=20).frequencies, b0.frequencies, rtol=1e-12)

    # K_rot = G K_al Gᵀ with G = blockdiag(Q) per 3 DOF (u_rot = Q u_al); the same for M.
    n = aligned.n_dofs
    gmat = np.kron(np.eye(n // 3), q)
    for a, b in zip(aligned.matrices()[:2], rotated.matrices()[:2]):
        a, b = a.toarray(), b.toarray()
        assert np.abs(b - gmat @ a @ gmat.T).max() < 1e-12 * np.abs(a).max()

    # Static: a tip load along the rotated local z gives P L³ / (3 E Iy) along it.
    P = 100.0
    ez = q @ np.array([0.0, 0.0, 1.0])
    u = static_tip(rotated, 13, np.concatenate([P * ez, np.zeros(3)]))
    assert u[:3] @ ez == pytest.approx(P * L ** 3 / (3 * E * IY), rel=1e-10)
    np.testing.assert_allclose(u[:3], (u[:3] @ ez) * ez, atol=1e-10 * abs(u[:3] @ ez))


# ------------------------------------------------------------------------------------------
# springs, masses, damping
# ------------------------------------------------------------------------------------------
def two_dof(m1=2.0, m2=0.7, k1=3.0e4, k2=1.2e4, c1=None, c2=None):
    frame = ptc.fe.Frame()
    frame.add_nodes([5, 9], [[0.0, 0.0, 0.0], [0.4, 0.0, 0.0]])
    frame.add_mass(5, m1)
    frame.add_mass(9, m2)
    frame.add_spring(5, [k1, 0.0, 0.0], damping=c1)
    frame.add_spring(9, [k2, 0.0, 0.0], damping=c2, to=5)
    frame.fix([5, 9], components=(2, 3, 4, 5, 6))
    return frame


def test_two_dof_mass_spring():
    m1, m2, k1, k2 = 2.0, 0.7, 3.0e4, 1.2e4
    basis = two_dof(m1, m2, k1, k2).modes(count=2)
    # det([[k1 + k2 - m1 w², -k2], [-k2, k2 - m2 w²]]) = 0
    a, b, c = m1 * m2, -((k1 + k2) * m2 + k2 * m1), k1 * k2
    lam = np.sort([(-b - np.sqrt(b * b - 4 * a * c)) / (2 * a), (-b + np.sqrt(b * b - 4 * a * c)) / (2 * a)])
    np.testing.assert_allclose(basis.frequencies, np.sqrt(lam) / TWO_PI, rtol=1e-12)
    # Shapes: x2/x1 = k2 / (k2 - m2 ω²), mass-normalised.
    phi = basis.shapes[[0, 6]]
    for r in range(2):
        assert phi[1, r] / phi[0, r] == pytest.approx(k2 / (k2 - m2 * lam[r]), rel=1e-10)
        assert m1 * phi[0, r] ** 2 + m2 * phi[1, r] ** 2 == pytest.approx(1.0, rel=1e-12)


def test_mass_with_inertia_on_six_springs():
    mass = 3.0
    inertia = np.array([[0.20, 0.03, -0.01], [0.03, 0.15, 0.02], [-0.01, 0.02, 0.30]])
    k = np.array([1e4, 2e4, 3e4, 50.0, 80.0, 120.0])
    frame = ptc.fe.Frame()
    frame.add_nodes(1, [0.1, 0.2, 0.3])
    frame.add_mass(1, mass, inertia=inertia)
    frame.add_spring(1, k)
    basis = frame.modes(count=6)
    lam = np.sort(np.concatenate([k[:3] / mass, la.eigh(np.diag(k[3:]), inertia, eigvals_only=True)]))
    np.testing.assert_allclose((TWO_PI * basis.frequencies) ** 2, lam, rtol=1e-12)


def test_rayleigh_damping_diagonal():
    alpha, beta = 0.8, 2.5e-5
    frame = straight_beam(n_el=10)
    frame.rayleigh_damping(alpha, beta)
    basis = frame.modes(count=10)
    assert basis.is_diagonal_damping
    w2 = (TWO_PI * basis.frequencies) ** 2
    np.testing.assert_allclose(basis.modal_damping_matrix(), np.diag(alpha + beta * w2), rtol=1e-12, atol=0)
    # Φᵀ (α M + β K) Φ by hand.
    k, m, c = frame.matrices()
    phi = basis.shapes
    by_hand = phi.T @ (alpha * m.toarray() + beta * k.toarray()) @ phi
    np.testing.assert_allclose(c.toarray(), alpha * m.toarray() + beta * k.toarray(), rtol=1e-14, atol=0)
    assert np.abs(by_hand - basis.modal_damping_matrix()).max() < 1e-10 * np.abs(by_hand).max()


def test_discrete_dampers_full_beta():
    frame = straight_beam(n_el=10)
    c_ground = np.array([40.0, 25.0, 60.0, 0.5, 0.0, 0.2])
    c_link = np.array([10.0, 0.0, 30.0])
    frame.add_spring(11, [1e3, 2e3, 3e3, 0, 0, 0], damping=c_ground)
    frame.add_spring(6, [0.0, 0.0, 0.0], damping=c_link, to=9)
    alpha, beta = 0.3, 1e-5
    frame.rayleigh_damping(alpha, beta)
    basis = frame.modes(count=15)
    assert not basis.is_diagonal_damping
    # C by hand: the dampers' entries plus α M + β K.
    n = frame.n_dofs
    c = np.zeros((n, n))
    r = 6 * 10 + np.arange(6)
    c[r, r] += c_ground
    a, b = 6 * 5 + np.arange(3), 6 * 8 + np.arange(3)
    c[a, a] += c_link
    c[b, b] += c_link
    c[a, b] -= c_link
    c[b, a] -= c_link
    k, m, c_pkg = frame.matrices()
    c_total = c + alpha * m.toarray() + beta * k.toarray()
    np.testing.assert_allclose(c_pkg.toarray(), c_total, rtol=1e-14, atol=1e-14 * np.abs(c_total).max())
    phi = basis.shapes
    by_hand = phi.T @ c_total @ phi
    beta_pkg = basis.modal_damping_matrix()
    assert np.abs(beta_pkg - by_hand).max() < 1e-10 * np.abs(by_hand).max()
    assert np.abs(by_hand - np.diag(np.diag(by_hand))).max() > 1e-3 * np.abs(by_hand).max()   # really full


@pytest.mark.parametrize("fixed", [True, False])
@pytest.mark.parametrize("cutoff", [30.0, 400.0, 2500.0])
def test_lanczos_with_a_cutoff_finds_exactly_the_modes_below_it(fixed, cutoff):
    """The Lanczos path counts the modes below max_frequency (Sylvester inertia) before its one run:
    it must return the same set as a dense eigensolution written here."""
    frame = straight_beam(n_el=40, fixed=fixed)
    k, m, _ = frame.matrices()
    free = frame.free_dofs()
    lam = la.eigh(k[free][:, free].toarray(), m[free][:, free].toarray(), eigvals_only=True)
    dense_freqs = np.sqrt(np.clip(lam, 0.0, None)) / (2 * np.pi)
    expected = dense_freqs[dense_freqs <= cutoff]
    expected[: 0 if fixed else 6] = 0.0                     # rigid-body modes of the free beam
    basis = frame.modes(max_frequency=cutoff, dense=False)
    assert basis.n_modes == expected.size
    np.testing.assert_allclose(basis.frequencies, expected, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("count", [10, 140, 147, 500])
def test_lumped_mass_frame_has_as_many_finite_modes_as_massive_dofs(count):
    """Massless beams with 1 kg lumped at each node: 3 finite modes per free node. Against the
    finite eigenvalues of the dense generalised problem (scipy's eigvals, infinite ones dropped)."""
    n = 50
    frame = ptc.fe.Frame()
    frame.add_nodes(np.arange(n), np.column_stack([np.linspace(0, 5, n), np.zeros(n), np.zeros(n)]))
    frame.add_beams(np.column_stack([np.arange(n - 1), np.arange(1, n)]), ptc.fe.BeamSection(1e-4, 1e-8, 2e-8, 2e-8),
                    ptc.fe.Material(210e9, 0.3, 0.0))
    for i in range(n):
        frame.add_mass(i, 1.0)
    frame.fix(0)
    k, m, _ = frame.matrices()
    free = frame.free_dofs()
    w = la.eigvals(k[free][:, free].toarray(), m[free][:, free].toarray())
    w = np.sort(w[np.isfinite(w)].real)
    expected = np.sqrt(w) / (2 * np.pi)
    assert expected.size == 3 * (n - 1)
    basis = frame.modes(count=count)
    assert basis.n_modes == min(count, expected.size)
    np.testing.assert_allclose(basis.frequencies, expected[:basis.n_modes], rtol=1e-8)
    phi = basis.shapes[free]
    np.testing.assert_allclose(phi.T @ (m[free][:, free] @ phi), np.eye(basis.n_modes), atol=1e-10)
    cut = frame.modes(max_frequency=50.0, dense=False)
    assert cut.n_modes == int((expected <= 50.0).sum())
