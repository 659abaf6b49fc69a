"""Universal File reading and writing (ptcoupling.io.uff), checked against pyuff directly."""

import sys
import warnings

import numpy as np
import pytest

import ptcoupling as ptc
from ptcoupling import InputError
from ptcoupling.io.uff import read_uff_basis, write_uff_basis, write_uff_response

pyuff = pytest.importorskip("pyuff")

E13 = np.vectorize(lambda x: float("%13.5E" % x), otypes=[float])   # what a 6E13.5 field holds


def _write(path, dsets):
    """Write hand-built dataset dicts with pyuff itself (not ptcoupling's writer)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pyuff.UFF(str(path)).write_sets(dsets, mode="overwrite")


def _read_raw(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sets = pyuff.UFF(str(path)).read_sets()
    return sets if isinstance(sets, list) else [sets]


def _nodes_2411(ids, xyz, cs=0):
    n = len(ids)
    return {"type": 2411, "node_nums": np.asarray(ids), "def_cs": np.full(n, 0), "disp_cs": np.full(n, cs),
            "color": np.full(n, 11), "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}


def _mode_55(k, ids, values, freq, mass=0.0, zeta=0.0, his=0.0, load_case=1):
    """values: (n_nodes, 3 or 6)."""
    ndv = values.shape[1]
    d = {"type": 55, "id1": "hand built", "id2": "NONE", "id3": "NONE", "id4": "NONE", "id5": "NONE",
         "model_type": 1, "analysis_type": 2, "data_ch": 3 if ndv == 6 else 2, "spec_data_type": 8,
         "data_type": 2, "n_data_per_node": ndv, "load_case": load_case, "mode_n": k, "freq": freq,
         "modal_m": mass, "modal_damp_vis": zeta, "modal_damp_his": his, "node_nums": np.asarray(ids)}
    for c in range(ndv):
        d[f"r{c + 1}"] = values[:, c]
    return d


@pytest.fixture
def source():
    """Node ids, coordinates, 6-DOF shapes, frequencies and ratios, exactly representable in E13.5."""
    rng = np.random.default_rng(7)
    ids = np.array([3, 10, 11, 25])
    xyz = rng.uniform(-2, 2, (4, 3))
    phi = E13(rng.standard_normal((4, 6, 3)) * 0.05)       # node, component, mode
    freqs = E13(np.array([4.5, 12.25, 31.75]))
    zeta = E13(np.array([0.01, 0.02, 0.035]))
    return ids, xyz, phi, freqs, zeta


def test_read_hand_written_6dof(tmp_path, source):
    ids, xyz, phi, freqs, zeta = source
    path = tmp_path / "modes.unv"
    _write(path, [_nodes_2411(ids, xyz)] + [_mode_55(k + 1, ids, phi[:, :, k], freqs[k], 1.0, zeta[k])
                                          for k in range(3)])
    b = read_uff_basis(path)
    assert b.n_modes == 3 and b.n_dofs == 24
    np.testing.assert_array_equal(b.node_ids, ids)
    np.testing.assert_array_equal(b.shapes, phi.reshape(24, 3))
    np.testing.assert_array_equal(b.frequencies, freqs)
    np.testing.assert_array_equal(b.coordinates, xyz)            # 2411 is double precision
    np.testing.assert_allclose(np.diag(b.modal_damping_matrix()), 2 * zeta * 2 * np.pi * freqs, rtol=1e-15)
    assert b.metadata["source"] == "uff" and "modal masses 1" in b.metadata["normalisation"]
    assert b.row(10, 4) == 6 + 3
    # the delegating classmethod
    np.testing.assert_array_equal(ptc.ModalBasis.from_uff(path).shapes, b.shapes)


def test_modal_masses_renormalised(tmp_path, source):
    ids, xyz, phi, freqs, zeta = source
    masses = np.array([2.5, 1.0, 40.0])
    path = tmp_path / "masses.unv"
    _write(path, [_nodes_2411(ids, xyz)] + [_mode_55(k + 1, ids, phi[:, :, k], freqs[k], masses[k], zeta[k])
                                          for k in range(3)])
    b = read_uff_basis(path)
    expected = phi.reshape(24, 3) / np.sqrt(masses)
    np.testing.assert_allclose(b.shapes, expected, rtol=1e-15, atol=0)
    assert "2 of 3 shapes" in b.metadata["normalisation"]
    assert b.metadata["modal_mass_max"] == 40.0


def test_modal_mass_zero_means_not_given(tmp_path, source):
    ids, xyz, phi, freqs, zeta = source
    path = tmp_path / "zero.unv"
    _write(path, [_mode_55(k + 1, ids, phi[:, :, k], freqs[k], 0.0) for k in range(3)])
    b = read_uff_basis(path)
    np.testing.assert_array_equal(b.shapes, phi.reshape(24, 3))
    assert "assumed" in b.metadata["normalisation"]
    assert b.coordinates is None and "assumed global" in b.metadata["frames"]
    np.testing.assert_array_equal(b.modal_damping_matrix(), 0.0)


def test_negative_modal_mass_refused(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    path = tmp_path / "neg.unv"
    _write(path, [_mode_55(1, ids, phi[:, :, 0], freqs[0], -1.0)])
    with pytest.raises(InputError, match="path: .*negative"):
        read_uff_basis(path)


def test_three_dof_data(tmp_path, source):
    ids, xyz, phi, freqs, zeta = source
    tr = phi[:, :3, :]
    path = tmp_path / "solid.unv"
    _write(path, [_nodes_2411(ids, xyz)] + [_mode_55(k + 1, ids, tr[:, :, k], freqs[k], 1.0, zeta[k])
                                          for k in range(3)])
    b = read_uff_basis(path)
    assert b.n_dofs == 12
    np.testing.assert_array_equal(b.dofs, np.column_stack([np.repeat(ids, 3), np.tile([1, 2, 3], 4)]))
    np.testing.assert_array_equal(b.shapes, tr.reshape(12, 3))
    assert b.row(25, 2) == 10
    with pytest.raises(InputError, match="no component 4"):
        b.row(25, 4)


def test_node_missing_from_a_mode_is_zero(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    path = tmp_path / "sparse.unv"
    _write(path, [_mode_55(1, ids, phi[:, :, 0], freqs[0]), _mode_55(2, ids[:2], phi[:2, :, 1], freqs[1])])
    b = read_uff_basis(path)
    expected = phi[:, :, :2].copy()
    expected[2:, :, 1] = 0.0
    np.testing.assert_array_equal(b.shapes, expected.reshape(24, 2))


def test_non_global_cs_refused(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    path = tmp_path / "local.unv"
    _write(path, [_nodes_2411(ids, xyz, cs=5), _mode_55(1, ids, phi[:, :, 0], freqs[0])])
    with pytest.raises(InputError, match="displacement coordinate system 5, not global"):
        read_uff_basis(path)
    # CS 1 without a dataset 2420 is the global system of FE exports
    _write(path, [_nodes_2411(ids, xyz, cs=1), _mode_55(1, ids, phi[:, :, 0], freqs[0])])
    assert read_uff_basis(path).n_modes == 1


def test_units_164_converted(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    units = {"type": 164, "units_code": 5, "units_description": "mm (milli newton)", "temp_mode": 1,
             "length": 1000.0, "force": 1000.0, "temp": 1.0, "temp_offset": 273.15}
    path = tmp_path / "mm.unv"
    _write(path, [units, _nodes_2411(ids, xyz)] + [_mode_55(k + 1, ids, phi[:, :, k], freqs[k], 1.0)
                                                 for k in range(3)])
    b = read_uff_basis(path)
    # file mass unit = mN s^2 / mm = 1 kg, file inertia unit = 1e-6 kg m^2
    expected = phi.copy()
    expected[:, 3:] *= np.sqrt(1000.0 * 1000.0)
    np.testing.assert_allclose(b.shapes, expected.reshape(24, 3), rtol=1e-15)
    np.testing.assert_allclose(b.coordinates, xyz / 1000.0, rtol=1e-15)
    np.testing.assert_array_equal(b.frequencies, freqs)
    assert "converted to SI" in b.metadata["units"] and b.metadata["unit_length_factor"] == 1000.0
    kept = read_uff_basis(path, units="file")
    np.testing.assert_array_equal(kept.shapes, phi.reshape(24, 3))
    np.testing.assert_array_equal(kept.coordinates, xyz)
    assert "file's units" in kept.metadata["units"]


def test_units_mm_tonne(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    units = {"type": 164, "units_code": 9, "units_description": "mm t s", "temp_mode": 1,
             "length": 1000.0, "force": 1.0, "temp": 1.0, "temp_offset": 273.15}
    path = tmp_path / "mmt.unv"
    _write(path, [units] + [_mode_55(k + 1, ids, phi[:, :, k], freqs[k], 1.0) for k in range(3)])
    b = read_uff_basis(path)
    expected = phi.copy()
    expected[:, :3] /= np.sqrt(1000.0)         # 1 file mass unit = 1 t: phi ∝ mass^-1/2
    expected[:, 3:] *= np.sqrt(1000.0)         # 1 file inertia unit = 1 t mm^2 = 1e-3 kg m^2
    np.testing.assert_allclose(b.shapes, expected.reshape(24, 3), rtol=1e-15)


def test_select_modes_and_load_case(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    path = tmp_path / "sel.unv"
    sets = [_mode_55(k + 1, ids, phi[:, :, k], freqs[k]) for k in range(3)]
    sets.append(_mode_55(1, ids, 2 * phi[:, :, 0], freqs[0], load_case=2))
    _write(path, sets)
    with pytest.raises(InputError, match="modes: mode number 1 appears in several"):
        read_uff_basis(path, modes=[1])
    b = read_uff_basis(path, modes=[3, 1], load_case=1)
    np.testing.assert_array_equal(b.shapes, phi.reshape(24, 3)[:, [2, 0]])
    np.testing.assert_array_equal(b.frequencies, freqs[[2, 0]])
    assert read_uff_basis(path, load_case=2).n_modes == 1
    with pytest.raises(InputError, match="modes: mode numbers \\[7\\]"):
        read_uff_basis(path, modes=[7], load_case=1)
    with pytest.raises(InputError, match="load_case"):
        read_uff_basis(path, load_case=9)


def test_hysteretic_damping(tmp_path, source):
    ids, xyz, phi, freqs, _ = source
    path = tmp_path / "his.unv"
    _write(path, [_mode_55(1, ids, phi[:, :, 0], freqs[0], 1.0, 0.01, his=0.02)])
    with pytest.raises(InputError, match="hysteretic"):
        read_uff_basis(path)
    b = read_uff_basis(path, hysteretic="ignore")
    assert "ignored" in b.metadata["hysteretic_damping"]


def test_no_modes_and_unreadable_files(tmp_path, source):
    ids, xyz, _, _, _ = source
    path = tmp_path / "nodes.unv"
    _write(path, [_nodes_2411(ids, xyz)])
    with pytest.raises(InputError, match="path: .*no dataset 55"):
        read_uff_basis(path)
    junk = tmp_path / "junk.unv"
    junk.write_text("this is not a universal file\n")
    with pytest.raises(InputError, match="path:"):
        read_uff_basis(junk)
    with pytest.raises(InputError, match="path: no such file"):
        read_uff_basis(tmp_path / "missing.unv")


def test_bad_reader_arguments(tmp_path):
    with pytest.raises(InputError, match="path:"):
        read_uff_basis(3)
    with pytest.raises(InputError, match="units:"):
        read_uff_basis(tmp_path / "x.unv", units="imperial")
    with pytest.raises(InputError, match="hysteretic:"):
        read_uff_basis(tmp_path / "x.unv", hysteretic="keep")
    with pytest.raises(InputError, match="modes:"):
        read_uff_basis(tmp_path / "x.unv", modes=[1.5])
    with pytest.raises(InputError, match="load_case:"):
        read_uff_basis(tmp_path / "x.unv", load_case="1")


# -- write_uff_basis ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def beam():
    return ptc.examples.beam_validation()


def test_write_basis_read_back_raw_and_with_reader(tmp_path, beam):
    b = beam.basis
    path = tmp_path / "beam.unv"
    b.to_uff(path)
    raw = _read_raw(path)
    units = [s for s in raw if s["type"] == 164]
    nodes = [s for s in raw if s["type"] == 2411]
    modes = [s for s in raw if s["type"] == 55]
    assert len(units) == 1 and units[0]["units_code"] == 1 and units[0]["length"] == 1.0
    assert len(nodes) == 1 and len(modes) == b.n_modes
    np.testing.assert_array_equal(nodes[0]["node_nums"], b.node_ids)
    np.testing.assert_array_equal(np.column_stack([nodes[0][c] for c in "xyz"]), b.coordinates)
    zeta = np.diag(b.modal_damping_matrix()) / (2 * b.omega)
    grid = b.shapes.reshape(-1, 6, b.n_modes)
    for k, s in enumerate(modes):
        assert (s["analysis_type"], s["data_ch"], s["spec_data_type"], s["n_data_per_node"]) == (2, 3, 8, 6)
        assert s["mode_n"] == k + 1 and s["load_case"] == 1 and s["modal_m"] == 1.0
        assert s["freq"] == E13(b.frequencies[k]) and s["modal_damp_vis"] == E13(zeta[k])
        np.testing.assert_array_equal(s["node_nums"], b.node_ids)
        for c in range(6):
            np.testing.assert_array_equal(s[f"r{c + 1}"], E13(grid[:, c, k]))
        assert s["id1"].startswith("ptcoupling")
    back = read_uff_basis(path)
    np.testing.assert_array_equal(back.shapes, E13(b.shapes))
    np.testing.assert_array_equal(back.frequencies, E13(b.frequencies))
    np.testing.assert_array_equal(back.coordinates, b.coordinates)
    np.testing.assert_array_equal(back.node_ids, b.node_ids)
    np.testing.assert_allclose(np.diag(back.modal_damping_matrix()), 2 * E13(zeta) * back.omega, rtol=1e-15)
    # the six-digit values are a fixed point: written again, they come back unchanged
    again = tmp_path / "again.unv"
    write_uff_basis(back, again)
    twice = read_uff_basis(again)
    np.testing.assert_array_equal(twice.shapes, back.shapes)
    np.testing.assert_array_equal(twice.frequencies, back.frequencies)
    np.testing.assert_array_equal(np.diag(twice.modal_damping_matrix()), np.diag(back.modal_damping_matrix()))


def test_write_basis_dofs_layout_and_no_coordinates(tmp_path):
    rng = np.random.default_rng(1)
    dofs = np.column_stack([np.repeat([5, 9], 3), np.tile([1, 2, 3], 2)])
    b = ptc.ModalBasis(rng.standard_normal((6, 2)), [0.0, 7.5], damping=[0.0, 0.03], dofs=dofs)
    path = tmp_path / "solid.unv"
    write_uff_basis(b, path)
    raw = _read_raw(path)
    assert not any(s["type"] == 2411 for s in raw)
    assert all(s["n_data_per_node"] == 3 and s["data_ch"] == 2 for s in raw if s["type"] == 55)
    back = read_uff_basis(path)
    np.testing.assert_array_equal(back.dofs, dofs)
    np.testing.assert_array_equal(back.shapes, E13(b.shapes))
    assert back.coordinates is None


def test_write_basis_names_residual_vectors_in_their_id_line(tmp_path):
    """Dataset 55 has no field for a residual vector: its fifth ID line says what it is, and the
    file reads back with every column a mode."""
    rng = np.random.default_rng(2)
    dofs = np.column_stack([np.repeat([5, 9], 3), np.tile([1, 2, 3], 2)])
    b = ptc.ModalBasis(rng.standard_normal((6, 3)), [1.0, 7.5, 40.0], damping=0.02, dofs=dofs,
                       residual=[False, False, True])
    path = tmp_path / "res.unv"
    write_uff_basis(b, path)
    lines = [s["id5"] for s in _read_raw(path) if s["type"] == 55]
    assert lines[0].startswith("Mode 1, frequency") and lines[1].startswith("Mode 2, frequency")
    assert lines[2].startswith("Residual vector 3, pseudo-frequency 4.0")
    back = read_uff_basis(path)
    assert not back.residual.any() and back.n_modes == 3
    np.testing.assert_array_equal(back.shapes, E13(b.shapes))


def test_write_basis_refusals(tmp_path):
    phi = np.eye(12)[:, :2]
    full = ptc.ModalBasis(phi, [5.0, 8.0], damping_matrix=[[1.0, 0.2], [0.2, 1.0]])
    with pytest.raises(InputError, match="basis: .*full damping matrix"):
        write_uff_basis(full, tmp_path / "f.unv")
    write_uff_basis(full.with_diagonal_damping(), tmp_path / "f.unv")
    rigid = ptc.ModalBasis(phi, [0.0, 8.0], damping_matrix=np.diag([1.0, 1.0]))
    with pytest.raises(InputError, match="basis: a 0 Hz mode"):
        write_uff_basis(rigid, tmp_path / "r.unv")
    with pytest.raises(InputError, match="basis:"):
        write_uff_basis("not a basis", tmp_path / "x.unv")
    with pytest.raises(InputError, match="path:"):
        write_uff_basis(full.with_diagonal_damping(), None)


# -- write_uff_response ------------------------------------------------------------------------
def _funcs(path):
    return [s for s in _read_raw(path) if s["type"] == 58]


def test_response_to_uff_double_precision(tmp_path, beam):
    r = beam.model().frequency_response(beam.frequencies, beam.powertrain_load, outputs=[(232, 3), (113, 1),
                                                                                          (13, 5)])
    for quantity, expected in (("displacement", r.outputs), ("velocity", r.velocity),
                               ("acceleration", r.acceleration)):
        path = tmp_path / f"{quantity}.uff"
        r.to_uff(path, quantity=quantity)
        sets = _funcs(path)
        assert len(sets) == 3
        for i, s in enumerate(sets):
            node, comp = r.output_labels[i]
            assert (s["rsp_node"], s["rsp_dir"], s["ref_node"], s["ref_dir"]) == (node, comp, 0, 0)
            assert s["func_type"] == 12 and s["ord_data_type"] == 6 and s["binary"] == 1
            assert s["abscissa_spacing"] == 1 and s["abscissa_spec_data_type"] == 18
            assert s["abscissa_axis_units_lab"] == "Hz"
            units = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}[quantity]
            assert s["ordinate_axis_units_lab"] == (units.replace("m", "rad", 1) if comp > 3 else units)
            assert s["ordinate_len_unit_exp"] == (0 if comp > 3 else 1)
            assert s["id2"] == "method=exact" and s["id1"].startswith("ptcoupling")
            np.testing.assert_allclose(s["x"], r.frequencies, rtol=1e-15, atol=0)
            # double precision: far below the 1e-12 of a 12-digit ASCII field
            err = np.abs(s["data"] - expected[:, i]).max() / np.abs(expected[:, i]).max()
            assert err <= 1e-15


def test_response_uneven_grid_and_single_frequency(tmp_path, beam):
    f = np.sort(np.random.default_rng(3).uniform(2.0, 90.0, 40))
    r = beam.model().frequency_response(f, beam.powertrain_load, outputs=beam.outputs)
    path = tmp_path / "uneven.uff"
    write_uff_response(r, path)
    (s,) = _funcs(path)
    assert s["abscissa_spacing"] == 0
    np.testing.assert_array_equal(s["x"], f)
    np.testing.assert_array_equal(s["data"], r.outputs[:, 0])
    one = beam.model().frequency_response([12.3456789], beam.powertrain_load, outputs=beam.outputs)
    write_uff_response(one, path)
    (s,) = _funcs(path)
    np.testing.assert_array_equal(s["x"], [12.3456789])
    np.testing.assert_array_equal(s["data"], one.outputs[:, 0])
    # a uniform grid whose step has no 6-digit form is written uneven, exactly
    g = np.linspace(0.5, 60.0, 2000)
    write_uff_response(beam.model().frequency_response(g, beam.powertrain_load, outputs=beam.outputs), path)
    (s,) = _funcs(path)
    assert s["abscissa_spacing"] == 0
    np.testing.assert_array_equal(s["x"], g)


def test_response_load_cases_frf(tmp_path, beam):
    f = np.linspace(2.0, 50.0, 49)
    r = beam.model().load_cases(f, np.eye(6), outputs=[(232, 3), (13, 2)])
    path = tmp_path / "cases.uff"
    write_uff_response(r, path, quantity="acceleration", function="frf",
                       reference=[(900, d) for d in range(1, 7)])
    sets = _funcs(path)
    assert len(sets) == 12
    for i in range(2):
        for case in range(6):
            s = sets[6 * i + case]
            assert s["func_type"] == 4 and s["load_case_id"] == case + 1
            assert (s["rsp_node"], s["rsp_dir"]) == r.output_labels[i]
            assert (s["ref_node"], s["ref_dir"]) == (900, case + 1)
            assert s["orddenom_axis_units_lab"] == ("N" if case < 3 else "N m")
            assert s["orddenom_force_unit_exp"] == 1
            expected = r.acceleration[:, i, case]
            assert np.abs(s["data"] - expected).max() <= 1e-15 * np.abs(expected).max()


def test_response_ascii_variant(tmp_path, beam):
    r = beam.frequency_response(np.linspace(1.0, 100.0, 100))
    path = tmp_path / "ascii.uff"
    write_uff_response(r, path, binary=False)
    (s,) = _funcs(path)
    assert s["binary"] == 0 and s["ord_data_type"] == 6
    err = np.abs(s["data"] - r.outputs[:, 0]).max() / np.abs(r.outputs).max()
    assert err < 1e-11               # E20.12: 12 significant digits, not double precision


def test_response_bad_arguments(tmp_path, beam):
    r = beam.frequency_response(np.linspace(1.0, 10.0, 4))
    for kwargs, name in (({"quantity": "jerk"}, "quantity"), ({"function": "psd"}, "function"),
                         ({"reference": [(1, 2, 3)]}, "reference"), ({"reference": (1, 9)}, "reference"),
                         ({"binary": "yes"}, "binary")):
        with pytest.raises(InputError, match=f"{name}:"):
            write_uff_response(r, tmp_path / "x.uff", **kwargs)
    with pytest.raises(InputError, match="path:"):
        write_uff_response(r, 5)
    with pytest.raises(InputError, match="response:"):
        write_uff_response(beam.basis, tmp_path / "x.uff")
    empty = beam.model().frequency_response([5.0], beam.powertrain_load)
    with pytest.raises(InputError, match="response: no outputs"):
        write_uff_response(empty, tmp_path / "x.uff")


def test_pyuff_missing(monkeypatch, tmp_path, beam):
    monkeypatch.setitem(sys.modules, "pyuff", None)
    with pytest.raises(ImportError, match=r"pip install ptcoupling\[uff\]"):
        read_uff_basis(tmp_path / "x.unv")
    write_uff_basis(beam.basis, tmp_path / "ok.unv")            # the writers do not need pyuff


def test_truncated_file_is_refused_not_shortened(tmp_path):
    """pyuff alone reads a file cut inside its last dataset as one mode fewer."""
    basis = ptc.ModalBasis(np.linalg.qr(np.random.default_rng(3).standard_normal((24, 3)))[0], [3.0, 7.0, 11.0],
                           damping=0.01, coordinates=np.arange(12.0).reshape(4, 3))
    write_uff_basis(basis, tmp_path / "b.uff")
    data = (tmp_path / "b.uff").read_bytes()
    (tmp_path / "cut.uff").write_bytes(data[: len(data) - 300])
    with pytest.raises(InputError, match="path: .*truncated"):
        read_uff_basis(tmp_path / "cut.uff")
    assert read_uff_basis(tmp_path / "b.uff").n_modes == 3


def test_ids_beyond_the_ten_character_field_are_refused(tmp_path):
    # An I10 field holds -999999999 .. 9999999999: a larger id would overflow into the next
    # field and read back as another node.
    pytest.importorskip("pyuff")
    big = 10_000_000_000
    basis = ptc.ModalBasis(np.eye(12)[:, :2], [5.0, 8.0], damping=0.02, nodes=[1, big])
    with pytest.raises(ptc.InputError, match=f"basis: id {big} does not fit"):
        basis.to_uff(tmp_path / "b.uff")
    assert not (tmp_path / "b.uff").exists()
    ok = ptc.ModalBasis(np.eye(12)[:, :2], [5.0, 8.0], damping=0.02, nodes=[1, big - 1])
    ok.to_uff(tmp_path / "ok.uff")
    assert list(ptc.ModalBasis.from_uff(tmp_path / "ok.uff").node_ids) == [1, big - 1]
    pm = ptc.CoupledModel(ptc.Powertrain(100.0, [0, 0, 0], np.eye(3)),
                          [ptc.Mount([0.1, 0, 0], 1e5, node=1)], basis)
    r = pm.frequency_response([1.0, 2.0], powertrain_load=[1, 0, 0, 0, 0, 0], outputs=[(big, 3)])
    with pytest.raises(ptc.InputError, match=f"response.output_labels: id {big} does not fit"):
        r.to_uff(tmp_path / "r.uff")
