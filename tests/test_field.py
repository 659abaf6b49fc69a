"""Full-field recovery: against the complex product written out, on every kind of destination."""

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling.field import field_response, recover_field


@pytest.fixture
def data():
    rng = np.random.default_rng(3)
    phi = rng.standard_normal((60, 7))
    q = rng.standard_normal((11, 7)) + 1j * rng.standard_normal((11, 7))
    return phi, q


def reference(phi, q, rows=None):
    p = phi if rows is None else phi[rows]
    return np.einsum("ik,jk->ij", p.astype(complex), q)     # the upcast product, written out


@pytest.mark.parametrize("order", ["C", "F"])
def test_recover_field_equals_the_complex_product(data, order):
    phi, q = data
    phi = np.asarray(phi, order=order)
    np.testing.assert_allclose(recover_field(phi, q), reference(phi, q), rtol=1e-13, atol=1e-13)
    rows = [5, 0, 59, 5]
    np.testing.assert_allclose(recover_field(phi, q, rows=rows), reference(phi, q, rows), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("budget", [1, 200, 10**9])
def test_blocks_under_any_budget_give_the_same_field(data, budget):
    phi, q = data
    out = np.empty((60, 11), dtype=complex)
    res = recover_field(phi, q, out=out, memory_budget=budget)
    assert res is out
    np.testing.assert_allclose(out, reference(phi, q), rtol=1e-13, atol=1e-13)
    strided = np.zeros((60, 22), dtype=complex)[:, ::2]           # not contiguous: the block path
    recover_field(phi, q, out=strided, memory_budget=budget)
    np.testing.assert_allclose(strided, reference(phi, q), rtol=1e-13, atol=1e-13)


def test_memory_mapped_destination(data, tmp_path):
    phi, q = data
    path = tmp_path / "field.npy"
    out = np.lib.format.open_memmap(path, mode="w+", dtype=np.complex128, shape=(60, 11))
    recover_field(phi, q, out=out, memory_budget=500)
    out.flush()
    del out
    np.testing.assert_allclose(np.load(path), reference(phi, q), rtol=1e-13, atol=1e-13)


def test_hdf5_destination(data, tmp_path):
    h5py = pytest.importorskip("h5py")
    phi, q = data
    with h5py.File(tmp_path / "field.h5", "w") as fh:
        dset = fh.create_dataset("field", shape=(60, 11), dtype=np.complex128)
        recover_field(phi, q, out=dset, memory_budget=1000)
        got = dset[...]
    np.testing.assert_allclose(got, reference(phi, q), rtol=1e-13, atol=1e-13)


def small_model(full_beta=False):
    rng = np.random.default_rng(11)
    n_nodes, n = 30, 9
    shapes = 0.05 * rng.standard_normal((6 * n_nodes, n))
    freqs = np.linspace(3.0, 70.0, n)
    if full_beta:
        b = rng.standard_normal((n, n)) * 0.5
        basis = ptc.ModalBasis(shapes, freqs, damping_matrix=b @ b.T + np.eye(n))
    else:
        basis = ptc.ModalBasis(shapes, freqs, damping=0.02)
    pt = ptc.Powertrain(400.0, [0.1, 0.0, 0.2], np.diag([20.0, 30.0, 35.0]))
    mounts = [ptc.Mount(p, 3e5, 300.0, node=i + 1) for i, p in enumerate([[0.4, 0.3, 0], [-0.4, 0.3, 0], [0, -0.4, 0]])]
    return ptc.CoupledModel(pt, mounts, basis)


@pytest.mark.parametrize("full_beta", [False, True])
@pytest.mark.parametrize("budget", [64, 10**9])
def test_field_response_in_chunks_equals_the_modal_solution(full_beta, budget, tmp_path):
    model = small_model(full_beta)
    f = np.linspace(1.0, 80.0, 37)
    load = np.outer(np.linspace(1, 2, f.size), [0, 0, 10.0, 220.0, 0, 0])
    chassis = {(7, 3): np.linspace(0, 5, f.size)}
    r = model.frequency_response(f, powertrain_load=load, chassis_load=chassis)
    expect = reference(model.chassis.shapes, r.modal)
    got = field_response(model, f, powertrain_load=load, chassis_load=chassis, memory_budget=budget)
    np.testing.assert_allclose(got, expect, rtol=1e-12, atol=1e-12 * np.abs(expect).max())
    rows = model.chassis.rows([(7, 3), (30, 1)])
    mm = np.lib.format.open_memmap(tmp_path / "f.npy", mode="w+", dtype=complex, shape=(2, f.size))
    field_response(model, f, powertrain_load=load, chassis_load=chassis, rows=rows, out=mm, memory_budget=budget)
    np.testing.assert_allclose(mm, expect[rows], rtol=1e-12, atol=1e-12 * np.abs(expect).max())


@pytest.mark.parametrize("kwargs, match", [
    (dict(modal=np.zeros((3, 6), complex)), "modal"),
    (dict(rows=[60]), "rows"),
    (dict(out=np.zeros((60, 10), complex)), "out"),
    (dict(out=np.zeros((60, 11), np.complex64)), "out"),
    (dict(memory_budget=0), "memory_budget"),
    (dict(shapes=np.zeros((60, 7), complex)), "shapes"),
])
def test_bad_arguments(data, kwargs, match):
    phi, q = data
    args = dict(shapes=phi, modal=q)
    args.update(kwargs)
    with pytest.raises(ptc.InputError, match=match):
        recover_field(**args)


@pytest.mark.parametrize("kwargs, match", [
    (dict(powertrain_load=np.zeros((36, 6))), r"powertrain_load: expected shape \(6,\) or \(37, 6\)"),
    (dict(chassis_load={(7, 3): np.ones(36)}), r"chassis_load\[\(7, 3\)\]: expected a scalar or shape \(37,\)"),
    (dict(chassis_load=[1, 2]), "chassis_load: expected a mapping"),
    (dict(rows=[10**6]), "rows"),
    (dict(memory_budget=1), "memory_budget"),
    (dict(out=np.zeros((180, 36), complex)), "out"),
])
def test_field_response_checks_everything_before_solving(kwargs, match, monkeypatch):
    model = small_model()
    solved = []
    original = model.frequency_response
    monkeypatch.setattr(model, "frequency_response", lambda *a, **k: solved.append(1) or original(*a, **k))
    with pytest.raises(ptc.InputError, match=match):
        field_response(model, np.linspace(1.0, 80.0, 37), memory_budget=kwargs.pop("memory_budget", 6080), **kwargs)
    assert not solved
