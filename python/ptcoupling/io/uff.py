"""Universal File (UFF/UNV) reading and writing: modal bases (datasets 15/2411, 55) and responses (58).

Reading uses pyuff (the ``uff`` extra: ``pip install ptcoupling[uff]``). The writers are
self-contained (the record layouts of the dataset definitions, checked against pyuff's
reader), so they work without pyuff.

Precision
---------
- Dataset 55 holds data at nodes in the fixed format ``6E13.5`` (six significant digits,
  frequency, modal mass and damping included); there is no double-precision variant, and
  readers (pyuff among them) cut the values at fixed 13-column fields. A basis written by
  :func:`write_uff_basis` therefore comes back rounded to six significant digits (each value
  exactly ``float("%13.5E" % value)``); a second write reproduces the file byte for byte. For
  a lossless copy use :meth:`ptcoupling.ModalBasis.save` (``.npz``/``.h5``).
- Dataset 2411 holds the coordinates in double precision (``1P3D25.16``).
- Dataset 58 is written as 58b (binary): the ordinate (complex) and an uneven abscissa as
  IEEE-754 doubles, exactly; the ASCII variant (``binary=False``) holds the ordinate as
  ``E20.12`` (12 digits) and an uneven abscissa as ``E13.5`` (6 digits).
"""

from __future__ import annotations

import datetime
import os
import warnings
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .._files import replaced_atomically
from ..errors import InputError
from .._validate import integer, integer_array

#: Displacement/definition coordinate systems taken as global when no dataset 2420 defines them
#: (0 in test software; 1 is the global part system of I-DEAS, gmsh and Salome exports).
GLOBAL_CS = (0, 1)
#: Dataset 58 function types written.
FUNCTION_TYPES = {"spectrum": 12, "frf": 4}
QUANTITIES = ("displacement", "velocity", "acceleration")
_QUANTITY = {  # spec data type, axis label, translation units, rotation units
    "displacement": (8, "Displacement", "m", "rad"),
    "velocity": (11, "Velocity", "m/s", "rad/s"),
    "acceleration": (12, "Acceleration", "m/s^2", "rad/s^2"),
}


def _pyuff() -> Any:
    try:
        import pyuff
    except ImportError:
        raise ImportError("reading Universal Files needs pyuff: pip install ptcoupling[uff]") from None
    return pyuff


def _path(path: Any, name: str = "path") -> str:
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise InputError(f"{name}: expected a file name (str or os.PathLike), got {type(path).__name__}")
    return os.fspath(path)


def _id(text: str) -> str:
    """An ID line: at most 80 ASCII characters, never blank."""
    text = text.encode("ascii", errors="replace").decode("ascii").replace("\n", " ").strip()
    return (text or "NONE")[:80]


def _fits_i10(values: Any, name: str) -> None:
    """Refuses integers the Universal File's I10 fields cannot hold (more than ten characters
    with the sign): written anyway they would run into the next field and read back as another
    number."""
    values = np.asarray(values, dtype=np.int64).ravel()
    bad = values[(values > 9_999_999_999) | (values < -999_999_999)]
    if bad.size:
        raise InputError(f"{name}: id {int(bad[0])} does not fit the Universal File's 10-character integer "
                         f"field (ids from -999999999 to 9999999999)")


def _e13(x: float) -> str:
    return "%13.5E" % x


# -- reading -----------------------------------------------------------------------------------
def _read_sets(path: str) -> List[Dict[str, Any]]:
    """The datasets this reader uses (15, 55, 164, 2411, 2420), each a pyuff dict."""
    pyuff = _pyuff()
    if not os.path.isfile(path):
        raise InputError(f"path: no such file {path!r}")
    # pyuff drops a last dataset that lacks its closing "-1" line without a word: a truncated
    # file would lose modes silently.
    with open(path, "rb") as fh:
        fh.seek(max(os.path.getsize(path) - 256, 0))
        tail = fh.read().rstrip()
    if not tail.endswith(b"-1") or tail.splitlines()[-1].strip() != b"-1":
        raise InputError(f"path: {path!r} does not end with a dataset delimiter line '    -1' "
                         "(truncated Universal File?)")
    wanted = (15, 55, 164, 2411, 2420)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            uff = pyuff.UFF(path)
            types = np.asarray(uff.get_set_types(), dtype=np.int64).reshape(-1)
            index = [int(i) for i in np.flatnonzero(np.isin(types, wanted))]
            if not index:
                sets: Any = []
            else:
                sets = uff.read_sets(index)
    except InputError:
        raise
    except Exception as exc:          # pyuff raises bare Exception on malformed files
        raise InputError(f"path: {path!r} is not a readable Universal File ({exc})") from None
    if isinstance(sets, dict):        # pyuff returns a dict, not a list, for a single set
        sets = [sets]
    if types.size == 0:
        raise InputError(f"path: {path!r} holds no Universal File datasets")
    return list(sets)


def _units(sets: List[Dict[str, Any]], path: str) -> Optional[Tuple[float, float, str, int]]:
    """(length factor, force factor, description, code) of dataset 164, or None."""
    found = {(float(s["length"]), float(s["force"]), str(s.get("units_description", "")).strip(),
              int(s.get("units_code", 0))) for s in sets if s.get("type") == 164}
    if not found:
        return None
    if len({f[:2] for f in found}) > 1:
        raise InputError(f"path: {path!r} has several datasets 164 with different units")
    length, force, desc, code = sorted(found)[0]
    if not (np.isfinite(length) and np.isfinite(force) and length > 0 and force > 0):
        raise InputError(f"path: {path!r} dataset 164 has invalid unit factors (length {length}, force {force})")
    return length, force, desc, code


def _coordinate_systems(sets: List[Dict[str, Any]]) -> Dict[int, Tuple[int, np.ndarray]]:
    systems: Dict[int, Tuple[int, np.ndarray]] = {}
    for s in sets:
        if s.get("type") == 2420:
            for label, kind, matrix in zip(s.get("CS_sys_labels", []), s.get("CS_types", []),
                                           s.get("CS_matrices", [])):
                systems[int(label)] = (int(kind), np.asarray(matrix, dtype=np.float64))
    return systems


def _is_global(label: int, systems: Dict[int, Tuple[int, np.ndarray]]) -> bool:
    if label in systems:
        kind, matrix = systems[label]
        return (kind == 0 and matrix.shape == (4, 3) and np.allclose(matrix[:3], np.eye(3), rtol=0, atol=1e-12)
                and np.allclose(matrix[3], 0.0, rtol=0, atol=1e-12))
    return label in GLOBAL_CS


def _nodes(sets: List[Dict[str, Any]], path: str) -> Dict[int, Tuple[np.ndarray, int, int, int]]:
    """node -> (xyz, definition CS, displacement CS, dataset) from datasets 2411 and 15."""
    out: Dict[int, Tuple[np.ndarray, int, int, int]] = {}
    for s in sets:
        if s.get("type") not in (15, 2411):
            continue
        ids = np.asarray(s["node_nums"], dtype=np.float64)
        xyz = np.column_stack([np.asarray(s[c], dtype=np.float64) for c in "xyz"])
        def_cs = np.asarray(s["def_cs"], dtype=np.float64)
        disp_cs = np.asarray(s["disp_cs"], dtype=np.float64)
        for i, node in enumerate(ids):
            key = int(node)
            if key in out and not np.array_equal(out[key][0], xyz[i]):
                raise InputError(f"path: {path!r} defines node {key} twice with different coordinates")
            out[key] = (xyz[i], int(def_cs[i]), int(disp_cs[i]), int(s["type"]))
    return out


def read_uff_basis(path: Any, *, modes: Any = None, load_case: Optional[int] = None, units: str = "si",
                   hysteretic: str = "refuse") -> Any:
    """Read a modal basis from a Universal File: nodes (2411 or 15), modes (55), units (164).

    Parameters
    ----------
    path : str or os.PathLike
    modes : sequence of int, optional
        Mode numbers (dataset 55 record 7 field 4) to read, in the order given; all the
        normal modes by default, in file order.
    load_case : int, optional
        Read only the datasets 55 of this load case number (record 7 field 3).
    units : {"si", "file"}, default "si"
        With a dataset 164 of non-SI units: ``"si"`` converts (coordinates ÷ length factor,
        translation shapes × √(force/length factor), rotation shapes × √(force · length
        factor), from mass-normalised shapes' units kg^-1/2 and (kg m²)^-1/2); ``"file"`` keeps
        the file's units. Either way ``metadata`` records the units. Without a dataset 164 the
        file is taken as SI.
    hysteretic : {"refuse", "ignore"}, default "refuse"
        What to do with nonzero modal hysteretic damping ratios (record 8 field 4), which a
        ModalBasis cannot hold (viscous only).

    Returns
    -------
    ModalBasis
        Modes from the datasets 55 with analysis type 2 (normal mode) and real data; others (e.g.
        frequency response, complex modes) are skipped. 6 values per node (data
        characteristic 3) give the ``nodes`` layout, 3 values per node (data characteristic 2,
        translations) the ``dofs`` layout ``(node, 1..3)``. Nodes are in order of first
        appearance; a node missing from a mode's dataset is zero there (the dataset 55
        convention). Frequencies from record 8 field 1, damping ratios from field 3.
        When a modal mass (field 2) is given and differs from 1, that shape is divided by its
        square root (mass-normalised); 0 means "not given" (the shape is taken as
        mass-normalised). ``metadata`` says what was done (``source``, ``path``,
        ``normalisation``, ``units``, ``frames``, ``modal_mass_min``/``max``).
        Coordinates from 2411/15 when present.

    Raises
    ------
    InputError
        Unreadable file, no normal modes, inconsistent datasets, a node displacement or
        definition coordinate system that is not global, negative modal masses, nonzero
        hysteretic damping (with ``hysteretic="refuse"``), bad arguments.

    Notes
    -----
    Coordinate systems: labels 0 and 1 are global unless a dataset 2420 defines them
    otherwise; any other label is refused, unless a dataset 2420 defines it as Cartesian with an
    identity transformation. Local frames are not rotated (transform the data first).
    """
    from ..basis import ModalBasis
    text = _path(path)
    if units not in ("si", "file"):
        raise InputError(f"units: expected 'si' or 'file', got {units!r}")
    if hysteretic not in ("refuse", "ignore"):
        raise InputError(f"hysteretic: expected 'refuse' or 'ignore', got {hysteretic!r}")
    wanted_modes = None
    if modes is not None:
        wanted_modes = integer_array(modes, "modes").reshape(-1)
        if wanted_modes.size == 0:
            raise InputError("modes: expected at least one mode number")
        if np.unique(wanted_modes).size != wanted_modes.size:
            raise InputError("modes: duplicate mode numbers")
    if load_case is not None:
        load_case = integer(load_case, "load_case")
    sets = _read_sets(text)
    found55 = [s for s in sets if s.get("type") == 55]
    normal = [s for s in found55 if int(s.get("analysis_type", -1)) == 2]
    if not normal:
        kinds = sorted({int(s.get("analysis_type", -1)) for s in found55})
        raise InputError(f"path: {text!r} has no dataset 55 of normal modes (analysis type 2)"
                         + (f"; found analysis types {kinds}" if kinds else ""))
    if load_case is not None:
        normal = [s for s in normal if int(s.get("load_case", 0)) == load_case]
        if not normal:
            raise InputError(f"load_case: no normal-mode dataset 55 of load case {load_case} in {text!r}")
    if wanted_modes is not None:
        by_number: Dict[int, Dict[str, Any]] = {}
        for s in normal:
            number = int(s.get("mode_n", 0))
            if number in by_number:
                raise InputError(f"modes: mode number {number} appears in several datasets 55 of {text!r}; "
                                 "give load_case too")
            by_number[number] = s
        missing = [int(m) for m in wanted_modes if int(m) not in by_number]
        if missing:
            raise InputError(f"modes: mode numbers {missing[:5]} are not in {text!r} "
                             f"(it has {sorted(by_number)[:10]}{'...' if len(by_number) > 10 else ''})")
        normal = [by_number[int(m)] for m in wanted_modes]
    for s in normal:
        if int(s.get("data_type", 2)) != 2:
            raise InputError(f"path: {text!r} mode {s.get('mode_n')}: complex normal-mode data (data type 5) "
                             "is not supported; real shapes are needed")
        if int(s.get("spec_data_type", 0)) not in (0, 1, 8):
            raise InputError(f"path: {text!r} mode {s.get('mode_n')}: specific data type "
                             f"{s.get('spec_data_type')} is not displacement (8, or 0/1 unknown/general)")
    ndv = {int(s["n_data_per_node"]) for s in normal}
    if len(ndv) != 1 or not ndv <= {3, 6}:
        raise InputError(f"path: {text!r} datasets 55 have {sorted(ndv)} values per node; expected all 3 or all 6")
    per_node = ndv.pop()
    comps = ["r1", "r2", "r3", "r4", "r5", "r6"][:per_node]

    # Nodes in order of first appearance.
    order: Dict[int, int] = {}
    for s in normal:
        nums = np.asarray(s["node_nums"]).astype(np.int64).reshape(-1)
        if np.unique(nums).size != nums.size:
            raise InputError(f"path: {text!r} mode {s.get('mode_n')}: a node appears twice in its dataset 55")
        for v in nums.tolist():
            order.setdefault(v, len(order))
    node_ids = np.fromiter(order.keys(), dtype=np.int64, count=len(order))
    n = len(normal)
    shapes = np.zeros((per_node * node_ids.size, n))
    freqs = np.empty(n)
    zeta = np.empty(n)
    mass = np.empty(n)
    hyster = np.empty(n)
    for j, s in enumerate(normal):
        nums = np.asarray(s["node_nums"]).astype(np.int64).reshape(-1)
        rows = np.array([order[v] for v in nums.tolist()], dtype=np.int64) * per_node
        for c, key in enumerate(comps):
            shapes[rows + c, j] = np.asarray(s[key], dtype=np.float64)
        freqs[j] = float(s.get("freq", 0.0))
        mass[j] = float(s.get("modal_m", 0.0))
        zeta[j] = float(s.get("modal_damp_vis", 0.0))
        hyster[j] = float(s.get("modal_damp_his", 0.0))
    if not np.isfinite(mass).all() or (mass < 0).any():
        raise InputError(f"path: {text!r} has negative or invalid modal masses (modes "
                         f"{[int(normal[j].get('mode_n', 0)) for j in np.flatnonzero(~(mass >= 0))][:5]})")
    if (hyster != 0).any() and hysteretic == "refuse":
        raise InputError(f"path: {text!r} has nonzero modal hysteretic damping ratios ({np.count_nonzero(hyster)} "
                         "modes), which a ModalBasis cannot hold; pass hysteretic='ignore' to drop them")
    metadata: Dict[str, Any] = {"source": "uff", "path": text, "datasets_55": n}
    scale = (mass > 0) & (mass != 1.0)
    if scale.any():
        shapes[:, scale] /= np.sqrt(mass[scale])
        metadata["normalisation"] = (f"mass-normalised by the reader: {np.count_nonzero(scale)} of {n} shapes "
                                     "divided by the square root of their modal mass (dataset 55 record 8)")
    elif (mass == 1.0).all():
        metadata["normalisation"] = "mass-normalised in the file (modal masses 1)"
    else:
        metadata["normalisation"] = ("assumed mass-normalised (no modal mass given for "
                                     f"{np.count_nonzero(mass == 0)} of {n} modes)")
    if (mass > 0).any():
        metadata["modal_mass_min"] = float(mass[mass > 0].min())
        metadata["modal_mass_max"] = float(mass[mass > 0].max())
    if (hyster != 0).any():
        metadata["hysteretic_damping"] = f"ignored (nonzero for {np.count_nonzero(hyster)} modes)"

    # Nodes and frames.
    node_table = _nodes(sets, text)
    systems = _coordinate_systems(sets)
    coordinates = None
    if node_table:
        absent = [int(v) for v in node_ids if int(v) not in node_table]
        if absent:
            raise InputError(f"path: {text!r} nodes {absent[:5]} of dataset 55 have no coordinates in "
                             "dataset 2411/15")
        entries = [node_table[int(v)] for v in node_ids]
        bad = [(int(v), e[1], e[2]) for v, e in zip(node_ids, entries)
               if not (_is_global(e[1], systems) and _is_global(e[2], systems))]
        if bad:
            v, d, u = bad[0]
            raise InputError(f"path: {text!r} node {v} (and {len(bad) - 1} more) has definition coordinate system "
                             f"{d} and displacement coordinate system {u}, not global; local frames are not "
                             "supported (transform the shapes to global axes first)")
        coordinates = np.array([e[0] for e in entries], dtype=np.float64)
        metadata["frames"] = "global (coordinate systems " + ", ".join(
            str(c) for c in sorted({e[2] for e in entries} | {e[1] for e in entries})) + ")"
    else:
        metadata["frames"] = "assumed global (no node dataset 2411/15)"

    unit = _units(sets, text)
    if unit is None:
        metadata["units"] = "SI assumed (no dataset 164)"
    else:
        fl, ff, desc, code = unit
        metadata["units"] = f"dataset 164 code {code} {desc!r}: length factor {fl:.17g}, force factor {ff:.17g}"
        metadata["unit_length_factor"] = fl
        metadata["unit_force_factor"] = ff
        if (fl != 1.0 or ff != 1.0) and units == "si":
            trans = np.sqrt(ff / fl)
            rot = np.sqrt(ff * fl)
            if per_node == 6:
                shapes = shapes.reshape(node_ids.size, 6, n)
                shapes[:, :3] *= trans
                shapes[:, 3:] *= rot
                shapes = shapes.reshape(6 * node_ids.size, n)
            else:
                shapes *= trans
            if coordinates is not None:
                coordinates = coordinates / fl
            metadata["units"] += "; converted to SI"
        elif fl != 1.0 or ff != 1.0:
            metadata["units"] += "; kept in the file's units (units='file')"

    labels: Dict[str, Any]
    if per_node == 6:
        labels = {"nodes": node_ids}
    else:
        labels = {"dofs": np.column_stack([np.repeat(node_ids, 3), np.tile(np.arange(1, 4), node_ids.size)])}
    try:
        basis = ModalBasis(shapes, freqs, damping=zeta, coordinates=coordinates, **labels)
    except InputError as exc:
        raise InputError(f"path: {text!r} holds an invalid modal basis ({exc})") from None
    basis.metadata = metadata
    return basis


# -- writing the basis -------------------------------------------------------------------------
def write_uff_basis(basis: Any, path: Any) -> None:
    """Write a basis as a Universal File: 164 (SI), 2411 (when it has coordinates) and one 55 per mode.

    - Dataset 164: units code 1 (SI), factors 1.
    - Dataset 2411: node label, definition and displacement coordinate system 1 (global, as
      written by I-DEAS, gmsh and Salome), color 11; coordinates in double precision.
    - Dataset 55 per mode: model type 1 (structural), analysis type 2 (normal mode), data
      characteristic 3 (6 DOF, ``nodes`` layout or any rotation present) or 2 (3 DOF
      translations, a ``dofs`` layout of components 1-3 only), specific data type 8
      (displacement), real data; record 7: load case 1, mode number k (1-based); record 8:
      frequency (Hz), modal mass 1, viscous damping ratio ζ_k = β_kk / (2 ω_k), hysteretic 0.
      ID lines: ``ptcoupling ModalBasis``, the selection or source, the date, the path's name,
      ``Mode k, frequency f Hz`` (``Residual vector k, pseudo-frequency f Hz`` for a column
      :attr:`~ptcoupling.ModalBasis.residual` marks: dataset 55 has no field for it, so the file
      reads back with every column a mode; ``with_residual`` marks them again). Components a
      ``dofs`` layout lacks are written as 0 (they come back as zero rows).

    Values in dataset 55 have six significant digits (format ``6E13.5``, see the module
    notes): reading the file back gives each value rounded so, exactly; use
    :meth:`ptcoupling.ModalBasis.save` for a lossless copy.

    Raises
    ------
    InputError
        ``basis`` is not a ModalBasis, has a full (non-diagonal) damping matrix (dataset 55
        holds one damping ratio per mode: write ``basis.with_diagonal_damping()``), or damping
        on a 0 Hz mode; ``path`` is not a file name.
    """
    from ..basis import ModalBasis
    if not isinstance(basis, ModalBasis):
        raise InputError(f"basis: expected a ptcoupling.ModalBasis, got {type(basis).__name__}")
    text = _path(path)
    if not basis.is_diagonal_damping:
        raise InputError("basis: dataset 55 holds one damping ratio per mode, not a full damping matrix; write "
                         "basis.with_diagonal_damping() or save the basis with basis.save()")
    omega = basis.omega
    beta = basis.modal_damping_diagonal()
    if ((omega == 0) & (beta != 0)).any():
        raise InputError("basis: a 0 Hz mode has nonzero modal damping, which has no damping ratio")
    zeta = np.where(omega > 0, beta / np.where(omega > 0, 2 * omega, 1.0), 0.0)
    node_ids = basis.node_ids
    _fits_i10(node_ids, "basis")
    index = {int(v): i for i, v in enumerate(node_ids)}
    if basis.layout == "nodes":
        per_node = 6
        grid = basis.shapes.reshape(node_ids.size, 6, basis.n_modes)
    else:
        per_node = 3 if (basis.dofs[:, 1] <= 3).all() else 6
        grid = np.zeros((node_ids.size, per_node, basis.n_modes))
        rows_node = np.array([index[int(v)] for v in basis.dofs[:, 0]], dtype=np.int64)
        grid[rows_node, basis.dofs[:, 1] - 1] = basis.shapes
    date = datetime.datetime.now().strftime("%d-%b-%y %H:%M:%S")
    info = basis.selection or str(basis.metadata.get("source", "")) or "NONE"
    name = os.path.basename(text)
    out: List[str] = []
    out.append("%6i\n%6i%74s\n" % (-1, 164, " "))
    out.append("%10i%-20s%10i\n" % (1, "SI: Meter (newton)"[:20], 2))
    out.append("%25.16E%25.16E%25.16E\n%25.16E\n" % (1.0, 1.0, 1.0, 273.15))
    out.append("%6i\n" % -1)
    if basis.coordinates is not None:
        out.append("%6i\n%6i%74s\n" % (-1, 2411, " "))
        for v, xyz in zip(node_ids.tolist(), basis.coordinates):
            out.append("%10i%10i%10i%10i\n" % (v, 1, 1, 11))
            out.append("%25.16E%25.16E%25.16E\n" % tuple(xyz))
        out.append("%6i\n" % -1)
    line_fmt = "%13.5E" * per_node + "\n"
    for k in range(basis.n_modes):
        out.append("%6i\n%6i%74s\n" % (-1, 55, " "))
        for line in ("ptcoupling ModalBasis", info, date, name,
                     (f"Residual vector {k + 1}, pseudo-frequency {basis.frequencies[k]:.6E} Hz"
                      if basis.residual[k] else f"Mode {k + 1}, frequency {basis.frequencies[k]:.6E} Hz")):
            out.append("%-80s\n" % _id(line))
        out.append("%10i%10i%10i%10i%10i%10i\n" % (1, 2, 3 if per_node == 6 else 2, 8, 2, per_node))
        out.append("%10i%10i%10i%10i\n" % (2, 4, 1, k + 1))
        out.append((_e13(basis.frequencies[k]) + _e13(1.0) + _e13(zeta[k]) + _e13(0.0)) + "\n")
        values = grid[:, :, k]
        for v, row in zip(node_ids.tolist(), values):
            out.append("%10i\n" % v)
            out.append(line_fmt % tuple(row))
        out.append("%6i\n" % -1)
    with open(text, "w", encoding="ascii", newline="\n") as fh:
        fh.write("".join(out))


# -- writing responses -------------------------------------------------------------------------
def _even_spacing(f: np.ndarray) -> Optional[Tuple[float, float]]:
    """(min, increment) as written in record 7 (E13.5) when they rebuild ``f`` to round-off."""
    if f.size < 2:
        return None
    start, inc = float(_e13(f[0])), float(_e13((f[-1] - f[0]) / (f.size - 1)))
    if inc <= 0:
        return None
    rebuilt = start + np.arange(f.size) * inc
    if np.abs(rebuilt - f).max() <= 8 * np.finfo(float).eps * max(np.abs(f).max(), np.finfo(float).tiny):
        return start, inc
    return None


def _references(reference: Any, n_cases: int) -> List[Tuple[int, int]]:
    if reference is None:
        return [(0, 0)] * n_cases
    ref = integer_array(reference, "reference")
    if ref.shape == (2,):
        ref = np.broadcast_to(ref, (n_cases, 2))
    if ref.shape != (n_cases, 2):
        raise InputError(f"reference: expected a (node, direction) pair or {n_cases} of them (one per load case), "
                         f"got shape {ref.shape}")
    if ((np.abs(ref[:, 1]) > 6) | (ref[:, 1] == 0)).any():
        raise InputError("reference: directions must be ±1..±6 (+X +Y +Z +RX +RY +RZ)")
    return [(int(a), int(b)) for a, b in ref]


def write_uff_response(response: Any, path: Any, quantity: str = "displacement", *, function: str = "spectrum",
                       reference: Any = None, binary: bool = True) -> None:
    """Write the output responses as Universal File datasets 58 (58b binary by default).

    One dataset per output DOF and load case (``outputs`` of shape (F, k), or (F, k, L) from
    :meth:`ptcoupling.CoupledModel.load_cases`: output-major, then load case).

    Parameters
    ----------
    response : Response
    path : str or os.PathLike
    quantity : {"displacement", "velocity", "acceleration"}, default "displacement"
        ``Response.outputs``, :attr:`~ptcoupling.Response.velocity` or :attr:`~ptcoupling.Response.acceleration`.
    function : {"spectrum", "frf"}, default "spectrum"
        ``"spectrum"`` (function type 12): the response to the load of the analysis, in m,
        m/s or m/s² (rad... for rotations) for that load; no reference DOF, no denominator.
        The right choice for ``frequency_response`` with a given load. ``"frf"`` (function
        type 4): each load case is a unit load, so the response is a transfer function per N
        (per N m for a moment reference, per unit load without a reference), e.g.
        ``load_cases(f, np.eye(6))``.
    reference : (node, direction) or sequence of them, optional
        Reference (excitation) node and direction ±1..±6 written in record 6, one per load case
        (or one for all); default node 0, direction 0 (none).
    binary : bool, default True
        58b: ordinate and uneven abscissa as IEEE-754 doubles (exact). False: ASCII, ordinate
        ``E20.12`` (12 digits), uneven abscissa ``E13.5``.

    Notes
    -----
    Record 6: function type; function id = running number 1..; version 0; load case id = l + 1
    for the load-case axis, else 0; response entity ``NONE``, response node and direction from
    ``output_labels`` (components 1..6 → +X +Y +Z +RX +RY +RZ); reference entity ``NONE``,
    node and direction from ``reference``. Record 7: ordinate data type 6 (complex double),
    number of points, abscissa even (1) when the grid is uniform and its start and step in
    ``E13.5`` rebuild it to round-off, else uneven (0, the abscissa stored with each point);
    z axis 0. Record 8: abscissa frequency (18), ``Hz``. Record 9: ordinate displacement (8),
    velocity (11) or acceleration (12), length exponent 1 (0 for rotations), units ``m``,
    ``m/s``, ``m/s^2`` (``rad``...). Record 10: denominator for ``"frf"``: excitation force (13),
    ``N`` (force exponent 1) or ``N m`` (a rotation reference), ``load`` with no reference;
    for ``"spectrum"`` none (0, ``NONE``). Record 11: z axis none. ID lines: ``ptcoupling``
    with the function and quantity, ``method=...``, the date, the load case, the response DOF.

    Raises
    ------
    InputError
        Bad arguments (named), a response without outputs.
    """
    from ..response import Response
    if not isinstance(response, Response):
        raise InputError(f"response: expected a ptcoupling.Response, got {type(response).__name__}")
    text = _path(path)
    if not isinstance(quantity, str) or quantity not in QUANTITIES:
        raise InputError(f"quantity: expected one of {', '.join(QUANTITIES)}, got {quantity!r}")
    if not isinstance(function, str) or function not in FUNCTION_TYPES:
        raise InputError(f"function: expected 'spectrum' or 'frf', got {function!r}")
    if not isinstance(binary, (bool, np.bool_)):
        raise InputError(f"binary: expected True or False, got {binary!r}")
    data = {"displacement": response.outputs, "velocity": response.velocity,
            "acceleration": response.acceleration}[quantity]
    data = np.asarray(data, dtype=np.complex128)
    f = np.asarray(response.frequencies, dtype=np.float64)
    labels = list(response.output_labels)
    if data.ndim not in (2, 3) or data.shape[:2] != (f.size, len(labels)):
        raise InputError(f"response: outputs of shape {data.shape} do not match {f.size} frequencies and "
                         f"{len(labels)} output labels")
    if not labels:
        raise InputError("response: no outputs to write (output_labels is empty)")
    if f.size == 0:
        raise InputError("response: no frequencies to write")
    cases = data.ndim == 3
    n_cases = data.shape[2] if cases else 1
    refs = _references(reference, n_cases)
    _fits_i10([node for node, _ in labels], "response.output_labels")
    _fits_i10([node for node, _ in refs], "reference")
    _fits_i10([len(labels) * n_cases], "response (the function count)")
    spec, axis_label, unit_t, unit_r = _QUANTITY[quantity]
    even = _even_spacing(f)
    date = datetime.datetime.now().strftime("%d-%b-%y %H:%M:%S")
    ftype = FUNCTION_TYPES[function]
    order = "<" if binary else "="
    chunks: List[bytes] = []
    func_id = 0
    for i, (node, comp) in enumerate(labels):
        node, comp = int(node), int(comp)
        rotation = comp > 3
        for case in range(n_cases):
            func_id += 1
            y = data[:, i, case] if cases else data[:, i]
            ref_node, ref_dir = refs[case]
            header: List[str] = []
            n_values = (2 if even else 3) * f.size
            if binary:
                header.append("%6i\n%6ib%6i%6i%12i%12i%6i%6i%12i%12i\n" % (-1, 58, 1, 2, 11, 8 * n_values,
                                                                            0, 0, 0, 0))
            else:
                header.append("%6i\n%6i%74s\n" % (-1, 58, " "))
            kind = "response spectrum" if function == "spectrum" else "FRF"
            for line in (f"ptcoupling {kind}: {quantity}", f"method={response.method}", date,
                         f"load case {case + 1}" if cases else "NONE",
                         f"node {node} component {comp}"):
                header.append("%-80s\n" % _id(line))
            header.append("%5i%10i%5i%10i %10s%10i%4i %10s%10i%4i\n" % (
                ftype, func_id, 0, case + 1 if cases else 0, "NONE", node, comp, "NONE", ref_node, ref_dir))
            start, inc = even if even is not None else (0.0, 0.0)
            header.append("%10i%10i%10i%13.5E%13.5E%13.5E\n" % (6, f.size, 1 if even else 0, start, inc, 0.0))
            header.append("%10i%5i%5i%5i %-20s %-20s\n" % (18, 0, 0, 0, "Frequency", "Hz"))
            header.append("%10i%5i%5i%5i %-20s %-20s\n" % (spec, 0 if rotation else 1, 0, 0, axis_label,
                                                           unit_r if rotation else unit_t))
            if function == "frf":
                if ref_dir == 0:
                    den = (13, 0, 0, "Load", "load")
                elif abs(ref_dir) > 3:
                    den = (13, 1, 1, "Moment", "N m")
                else:
                    den = (13, 0, 1, "Force", "N")
            else:
                den = (0, 0, 0, "NONE", "NONE")
            header.append("%10i%5i%5i%5i %-20s %-20s\n" % (den[0], den[1], den[2], 0, den[3], den[4]))
            header.append("%10i%5i%5i%5i %-20s %-20s\n" % (0, 0, 0, 0, "NONE", "NONE"))
            if even:
                values = np.column_stack([y.real, y.imag]).reshape(-1)
            else:
                values = np.column_stack([f, y.real, y.imag]).reshape(-1)
            chunks.append("".join(header).encode("ascii"))
            if binary:
                chunks.append(np.ascontiguousarray(values, dtype=order + "f8").tobytes())
            else:
                if even:
                    body = "".join("%20.12E" * len(row) % tuple(row) + "\n"
                                   for row in (values[j:j + 4] for j in range(0, values.size, 4)))
                else:
                    body = "".join("%13.5E%20.12E%20.12E\n" % tuple(values[j:j + 3])
                                   for j in range(0, values.size, 3))
                chunks.append(body.encode("ascii"))
            chunks.append(b"%6i\n" % -1)
    with replaced_atomically(text) as tmp, open(tmp, "wb") as fh:
        fh.write(b"".join(chunks))


__all__ = ["read_uff_basis", "write_uff_basis", "write_uff_response"]
