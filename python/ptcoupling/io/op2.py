"""Nastran SOL 103 OP2 reader: a chassis :class:`~ptcoupling.ModalBasis` from real eigenvectors.

Needs the ``nastran`` extra (pyNastran). What is read, and what is done with it:

- eigenvectors (``OUGV1``-type tables) in each grid's output (CD) frame, rotated here to the
  basic frame from the coordinate-system definitions of the OP2 geometry (``GEOM1``):
  rectangular, cylindrical and spherical frames, the latter two at each grid's position;
- frequencies from the eigenvalues, ``f = sqrt(max(λ, 0)) / 2π`` (never pyNastran's
  ``mode_cycles``, which holds ω for NX files);
- mass normalisation checked against the generalised masses of ``LAMA``, re-normalised when
  they are not 1;
- explicit unit conversion to SI (``scale=``), WTMASS and UNITSYS recorded;
- a subset of grids (``nodes=``) read straight from the file with ``numpy.memmap``,
  without loading the eigenvector table.
"""

from __future__ import annotations

import logging
import math
import numbers
import os
import warnings
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, Dict, List, Optional, Tuple

import numpy as np

from ..errors import InputError

if TYPE_CHECKING:
    from ..basis import ModalBasis

__all__ = ["read_op2", "NonSIUnitsWarning", "SCALE_PRESETS"]

_LBF = 4.4482216152605  # N
_INCH = 0.0254  # m
_FOOT = 0.3048  # m

#: Named unit systems accepted by ``scale=``: (metres per length unit, kg per mass unit), the
#: mass unit being the one of the solution (force·s²/length), i.e. after WTMASS.
SCALE_PRESETS: Dict[str, Tuple[float, float]] = {
    "m-kg-s": (1.0, 1.0),
    "mm-t-s": (1e-3, 1e3),      # N, tonne (Mg); Nastran UNITSYS MN-MM
    "mm-kg-s": (1e-3, 1.0),     # mN
    "in-lbf-s": (_INCH, _LBF / _INCH),   # lbf·s²/in (slinch) = 175.127 kg
    "ft-lbf-s": (_FOOT, _LBF / _FOOT),   # slug = 14.594 kg
}
# (systems with another time unit, e.g. mm-kg-ms, would change the frequencies: not supported)

_SOLID_TYPES = {"CHEXA", "CPENTA", "CTETRA", "CPYRAM", "CHEXA20", "CPENTA15", "CTETRA10"}
_EIGENVECTOR_TABLES = {"OUGV1", "BOUGV1", "OUG1", "OPHIG", "BOPHIG", "OUGV1PAT"}
_BASIC_TABLES = {"BOUGV1", "BOPHIG"}
_MASS_TOL = 1e-3      # |generalised mass - 1| accepted as mass-normalised
_NEG_EIG_TOL = 1e-8   # negative eigenvalue accepted as round-off below this × max|λ|


class NonSIUnitsWarning(UserWarning):
    """The OP2 looks non-SI (WTMASS != 1 or a UNITSYS parameter) and no ``scale`` was given."""


class _Op2FormatError(Exception):
    """The direct (memmap) eigenvector reader met a structure it does not handle."""


# --------------------------------------------------------------------------------------------
# public entry point
# --------------------------------------------------------------------------------------------

def read_op2(path: Any, subcase: Optional[int] = None, nodes: Any = None,
             scale: Any = None) -> "ModalBasis":
    """Read the real eigenvectors of a Nastran SOL 103 OP2 file as a :class:`~ptcoupling.ModalBasis`.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.op2`` file (32- or 64-bit, either endianness).
    subcase : int, optional
        Subcase id of the eigenvectors. ``None`` takes the only one; with several, an
        :class:`~ptcoupling.InputError` lists them.
    nodes : iterable of int, optional
        Grid (or scalar point) ids to keep, in this order (no duplicates). Their rows are read
        directly from the eigenvector records with ``numpy.memmap``: the memory needed is
        O(len(nodes) × n_modes) for the shapes plus O(n_grids) words for one column of grid
        ids and the geometry, never the whole table, so a multi-GB OP2 works. Unknown ids
        raise :class:`~ptcoupling.InputError`.
    scale : None, str or mapping, optional
        Units of the file, converted to SI (m, kg, s; the time unit must be s):

        - ``None``: the file is taken to be SI already (a :class:`NonSIUnitsWarning` is issued
          when WTMASS != 1 or a UNITSYS parameter other than SI says otherwise);
        - a preset name, one of :data:`SCALE_PRESETS`: ``"m-kg-s"``, ``"mm-t-s"``,
          ``"mm-kg-s"``, ``"in-lbf-s"``, ``"ft-lbf-s"``;
        - a mapping with ``"length"`` (metres per file length unit) and one of ``"mass"``
          (kg per *solution* mass unit, force·s²/length: what the modes are normalised to,
          i.e. after WTMASS), ``"force"`` (N per force unit; mass = force·s²/length) or
          ``"input_mass"`` (kg per unit of the masses entered in the bulk data; the solution
          mass unit is then ``input_mass / WTMASS`` with WTMASS read from the file).

        Nastran normalises ``Φᵀ (WTMASS·M) Φ = I``, so WTMASS only enters through the solution
        mass unit ``m_u``. With length unit ``L`` (m): translations scale by ``1/sqrt(m_u)``,
        rotations by ``1/(L·sqrt(m_u))``, coordinates by ``L``, frequencies are unchanged.
        (A receptance φφᵀ/ω² is length/force for translations, 1/(force·length) for
        rotations.)

    Returns
    -------
    ModalBasis
        ``shapes`` (N, n) mass-normalised in SI, basic-frame axes; ``frequencies`` (n,) Hz;
        rows node-major ``T1..R3`` (``nodes=`` labels) when every point has 6 DOF, otherwise
        ``dofs`` (N, 2) labels: scalar points (SPOINT/EPOINT) have one row (component 1), and
        grids connected only to solid elements (CHEXA/CPENTA/CTETRA/CPYRAM, when the OP2 has
        element geometry and their rotations are zero in every mode) have rows T1..T3 only.
        ``coordinates`` (N_nodes, 3) m in the basic frame in the order of ``node_ids``, or
        ``None`` when the file has no grid geometry or the layout has scalar points.
        ``metadata`` records the source, program, subcase, titles, normalisation, generalised
        mass range, unit factors, CD frames by type and the node subset.

        Residual vectors: Nastran (RESVEC, or the U6 set with AMSES/AMLS) writes its residual
        vectors into the eigenvector table after the modes, each with a pseudo-eigenvalue, and
        neither the eigenvector records nor the LAMA table mark them (no flag, an extraction
        order like a mode's). They are therefore read as modes: ``basis.residual`` is all
        False. Where they are known (e.g. the columns above the EIGRL range), mark them with
        :meth:`ptcoupling.ModalBasis.with_residual` so that :meth:`~ptcoupling.ModalBasis.select`
        keeps them.

    Raises
    ------
    InputError
        Bad arguments, unreadable or non-OP2 file, no or complex eigenvectors, clearly
        negative eigenvalues, MAX-normalised shapes without generalised masses, unknown ids.
    ImportError
        pyNastran is not installed (``pip install ptcoupling[nastran]``).

    Notes
    -----
    Normalisation rule: with generalised masses (LAMA) all within 1e-3 of 1 the shapes are
    kept; otherwise each mode is divided by ``sqrt(generalised mass)``. Without LAMA the
    normalisation cannot be verified: when every mode has ``max |component| == 1`` the file
    is MAX-normalised and refused (the mass matrix is needed to fix it); otherwise it is
    accepted as mass-normalised and ``metadata["normalisation"]`` says so.

    Eigenvalues: ``λ < 0`` with ``|λ| <= 1e-8 max|λ|`` (round-off of rigid-body modes) gives
    0 Hz, the mode kept; a more negative one raises :class:`~ptcoupling.InputError`.

    Without grid geometry in the OP2 (no GEOM1) the output frames are unknown and the shapes
    are taken as written (correct when every grid's CD frame is basic); the metadata says so.
    """
    path_s = _check_path(path)
    if subcase is not None:
        subcase = _check_int(subcase, "subcase")
    node_list = None if nodes is None else _check_nodes(nodes)
    length_scale, mass_key, mass_value, preset = check_scale(scale)
    op2 = _read_pynastran(path_s, with_eigenvectors=node_list is None)

    # -- eigenvectors: which subcase, which table ---------------------------------------------
    if node_list is None:
        vectors = _pynastran_vectors(op2, path_s)
    else:
        vectors = _memmap_subcases(path_s)
    if not vectors:
        raise InputError(f"path: {path_s} holds no eigenvectors (no OUGV1 table of a SOL 103 run)")
    if subcase is None:
        if len(vectors) > 1:
            raise InputError(f"subcase: {path_s} has eigenvectors for subcases {sorted(vectors)}; give one")
        subcase = next(iter(vectors))
    elif subcase not in vectors:
        raise InputError(f"subcase: no eigenvectors for subcase {subcase} in {path_s}; "
                         f"available: {sorted(vectors)}")
    vec = vectors[subcase]
    if vec["complex"]:
        raise InputError(f"path: the eigenvectors of subcase {subcase} in {path_s} are complex; "
                         "a ModalBasis needs real modes (SOL 103)")

    if node_list is None:
        ids, gtypes, data = vec["ids"], vec["gridtypes"], vec["data"]
    else:
        ids, gtypes, data = _memmap_rows(path_s, vec, node_list)
    # data: (n_modes, n_points, 6) float64 in the output frames, file units
    eigenvalues = np.asarray(vec["eigenvalues"], dtype=np.float64)
    modes = np.asarray(vec["modes"], dtype=np.int64)
    n_modes = data.shape[0]
    if eigenvalues.shape != (n_modes,):
        raise InputError(f"path: {path_s}: {n_modes} eigenvectors but {eigenvalues.size} eigenvalues")
    bad_type = sorted(set(np.unique(gtypes).tolist()) - {1, 2, 3})
    if bad_type:
        raise InputError(f"path: {path_s}: unsupported point types {bad_type} in the eigenvectors "
                         "(1 GRID, 2 SPOINT, 3 EPOINT are read)")

    meta: Dict[str, Any] = {"source": os.path.abspath(path_s), "reader": "ptcoupling.io.op2.read_op2",
                            "program": _program(op2), "subcase": int(subcase),
                            "table": vec["table"], "title": vec["title"], "subtitle": vec["subtitle"],
                            "label": vec["label"], "n_modes": int(n_modes),
                            "eigenvector_read": "pyNastran" if node_list is None else "numpy.memmap (nodes subset)"}

    # -- frequencies -------------------------------------------------------------------------
    frequencies = _frequencies(eigenvalues, path_s, meta)

    # -- normalisation -----------------------------------------------------------------------
    if node_list is None:
        peaks = lambda: np.abs(data).reshape(n_modes, -1).max(axis=1)  # noqa: E731
    else:
        peaks = lambda: _memmap_peaks(path_s, vec)  # noqa: E731
    data = _normalise(op2, data, modes, eigenvalues, path_s, meta, peaks)

    # -- units -------------------------------------------------------------------------------
    params = _params(op2)
    wtmass = float(params.get("WTMASS", 1.0))
    unitsys = params.get("UNITSYS")
    meta["wtmass"] = wtmass
    if unitsys is not None:
        meta["unitsys"] = str(unitsys)
    if mass_key is None:
        length_scale, mass_unit = 1.0, 1.0
        meta["scale"] = "none (file taken as SI)"
        hints = []
        if not math.isclose(wtmass, 1.0, rel_tol=1e-6):
            hints.append(f"WTMASS = {wtmass:g}")
        if unitsys is not None and str(unitsys).upper() not in ("", "SI", "M-KG-S", "KG-N-M"):
            hints.append(f"UNITSYS = {unitsys}")
        if hints:
            meta["units_warning"] = ", ".join(hints) + " but no scale given"
            warnings.warn(f"{path_s}: {', '.join(hints)} suggest non-SI units, read as SI; "
                          "pass scale= (e.g. 'in-lbf-s', 'mm-t-s' or {'length': ..., 'mass': ...})",
                          NonSIUnitsWarning, stacklevel=3)
    else:
        if mass_key == "mass":
            mass_unit = mass_value
        elif mass_key == "force":
            mass_unit = mass_value / length_scale
        else:  # input_mass
            mass_unit = mass_value / wtmass
        meta["scale"] = preset if preset is not None else "mapping"
    meta["scale_length_m"] = float(length_scale)
    meta["scale_mass_kg"] = float(mass_unit)
    data[:, :, :3] /= math.sqrt(mass_unit)
    data[:, :, 3:] /= length_scale * math.sqrt(mass_unit)

    # -- frames and coordinates ----------------------------------------------------------------
    coordinates = _frames_and_coordinates(op2, ids, gtypes, data, vec["table"], params, meta)
    if coordinates is not None:
        coordinates = coordinates * length_scale

    # -- DOF layout ----------------------------------------------------------------------------
    solid_only = _solid_only_grids(op2, ids, gtypes, data, meta)
    shapes, labels = _layout(ids, gtypes, data, solid_only)
    if meta.get("layout") is None:
        meta["layout"] = "6 DOF per grid, node-major" if labels is None else "dofs labels"
    if labels is not None and (gtypes != 1).any():
        coordinates = None
        meta["coordinates"] = "omitted: scalar points have no position"
    meta["node_subset"] = "all" if node_list is None else f"{len(node_list)} of the file's points"
    meta["n_points"] = int(ids.size)

    from ..basis import ModalBasis
    kwargs = dict(nodes=ids) if labels is None else dict(dofs=labels)
    basis = ModalBasis(shapes, frequencies, coordinates=coordinates, **kwargs)
    basis.metadata = {k: (v if isinstance(v, (str, int, float)) else str(v)) for k, v in meta.items()}
    return basis


# --------------------------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------------------------

def _check_path(path: Any) -> str:
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a file path (str or os.PathLike), got {type(path).__name__}")
    p = os.fspath(path)
    if not isinstance(p, str):
        raise InputError(f"path: expected a text path, got {type(p).__name__}")
    if not os.path.isfile(p):
        raise InputError(f"path: no such file: {p}")
    with open(p, "rb") as f:
        head = f.read(8)
    if len(head) < 8 or (int.from_bytes(head[:4], "little") not in (4, 8)
                         and int.from_bytes(head[:4], "big") not in (4, 8)):
        raise InputError(f"path: {p} is not an OP2 file (no Fortran record of 4 or 8 bytes at its start)")
    return p


def _check_int(value: Any, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise InputError(f"{name}: expected an integer, got {value!r}")
    return int(value)


def _check_nodes(nodes: Any) -> List[int]:
    if isinstance(nodes, (str, bytes, Mapping)) or not isinstance(nodes, (Iterable, np.ndarray)):
        raise InputError(f"nodes: expected an iterable of grid ids, got {type(nodes).__name__}")
    arr = np.asarray(list(nodes) if not isinstance(nodes, np.ndarray) else nodes, dtype=object).reshape(-1)
    out = [_check_int(v, "nodes") for v in arr]
    if not out:
        raise InputError("nodes: expected at least one grid id")
    uniq, counts = np.unique(out, return_counts=True)
    if (counts > 1).any():
        raise InputError(f"nodes: duplicate grid ids {uniq[counts > 1][:5].tolist()}")
    return out


def _positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name}: expected a positive number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise InputError(f"{name}: expected a positive finite number, got {v!r}")
    return v


def check_scale(scale: Any) -> Tuple[float, Optional[str], float, Optional[str]]:
    """(length factor, mass key or None, its value, preset name)."""
    if scale is None:
        return 1.0, None, 1.0, None
    if isinstance(scale, str):
        key = scale.strip().lower()
        if key not in SCALE_PRESETS:
            raise InputError(f"scale: unknown unit system {scale!r}; presets: {sorted(SCALE_PRESETS)} "
                             "or a mapping {'length': m, 'mass' | 'force' | 'input_mass': ...}")
        length, mass = SCALE_PRESETS[key]
        return length, "mass", mass, key
    if not isinstance(scale, Mapping):
        raise InputError(f"scale: expected None, a preset name or a mapping, got {type(scale).__name__}")
    unknown = set(scale) - {"length", "mass", "force", "input_mass"}
    if unknown:
        raise InputError(f"scale: unknown keys {sorted(map(str, unknown))}; "
                         "expected 'length' and one of 'mass', 'force', 'input_mass'")
    if "length" not in scale:
        raise InputError("scale: missing 'length' (metres per file length unit)")
    length = _positive(scale["length"], "scale['length']")
    given = [k for k in ("mass", "force", "input_mass") if k in scale]
    if len(given) != 1:
        raise InputError(f"scale: give exactly one of 'mass', 'force', 'input_mass', got {given}")
    return length, given[0], _positive(scale[given[0]], f"scale[{given[0]!r}]"), None


# --------------------------------------------------------------------------------------------
# pyNastran
# --------------------------------------------------------------------------------------------

def _quiet_logger() -> logging.Logger:
    log = logging.getLogger("ptcoupling.io.op2.pyNastran")
    if not log.handlers:
        log.addHandler(logging.NullHandler())
    log.propagate = False
    log.setLevel(logging.CRITICAL + 10)
    return log


def _read_pynastran(path: str, with_eigenvectors: bool) -> Any:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from pyNastran.op2.op2_geom import OP2Geom
    except ImportError as exc:  # pragma: no cover - exercised without the extra
        raise ImportError("reading OP2 files needs pyNastran: pip install ptcoupling[nastran]") from exc
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            op2 = OP2Geom(debug=None, log=_quiet_logger())
            op2.set_results(["eigenvectors", "eigenvalues"] if with_eigenvectors else ["eigenvalues"])
            op2.read_op2(path, build_dataframe=False)
    except MemoryError:
        raise
    except Exception as exc:
        raise InputError(f"path: {path} could not be read as an OP2 file "
                         f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    return op2


def _program(op2: Any) -> str:
    fmt = str(getattr(op2, "_nastran_format", "") or "").lower()
    if fmt.startswith("nx") or getattr(op2, "is_nx", False):
        return "NX"
    if fmt.startswith("msc") or getattr(op2, "is_msc", False):
        return "MSC"
    return fmt.upper() or "unknown"


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode("latin-1")
    return str(value or "").strip()


def _pynastran_vectors(op2: Any, path: str) -> Dict[int, Dict[str, Any]]:
    out: Dict[int, Dict[str, Any]] = {}
    for key, vec in getattr(op2, "eigenvectors", {}).items():
        isub = int(getattr(vec, "isubcase", key if isinstance(key, numbers.Integral) else key[0]))
        is_complex = bool(getattr(vec, "is_complex", False)) or np.iscomplexobj(vec.data)
        entry = {"table": _text(getattr(vec, "table_name", "OUGV1")), "title": _text(vec.title),
                 "subtitle": _text(getattr(vec, "subtitle", "")), "label": _text(getattr(vec, "label", "")),
                 "complex": is_complex, "modes": np.asarray(vec.modes, dtype=np.int64)}
        if not is_complex:
            entry["data"] = np.asarray(vec.data, dtype=np.float64)
            entry["ids"] = np.asarray(vec.node_gridtype[:, 0], dtype=np.int64)
            entry["gridtypes"] = np.asarray(vec.node_gridtype[:, 1], dtype=np.int64)
            entry["eigenvalues"] = np.asarray(vec.eigns, dtype=np.float64)
        out[isub] = entry
    return out


def _params(op2: Any) -> Dict[str, Any]:
    out = {}
    for name, par in getattr(op2, "params", {}).items():
        vals = getattr(par, "values", None)
        if vals:
            out[str(name).upper()] = vals[0]
    return out


# --------------------------------------------------------------------------------------------
# frequencies and normalisation
# --------------------------------------------------------------------------------------------

def _frequencies(lam: np.ndarray, path: str, meta: Dict[str, Any]) -> np.ndarray:
    if not np.isfinite(lam).all():
        raise InputError(f"path: {path}: non-finite eigenvalues")
    top = float(np.abs(lam).max()) if lam.size else 0.0
    tol = _NEG_EIG_TOL * top
    bad = np.flatnonzero(lam < -tol)
    if bad.size:
        raise InputError(f"path: {path}: clearly negative eigenvalues {lam[bad][:5].tolist()} (modes "
                         f"{(bad[:5] + 1).tolist()}), beyond round-off of the largest {top:g}: "
                         "an unstable or mis-constrained model")
    neg = int((lam < 0).sum())
    meta["negative_eigenvalues_zeroed"] = neg
    meta["rigid_body_modes"] = int((lam <= tol).sum())
    return np.sqrt(np.maximum(lam, 0.0)) / (2.0 * np.pi)


def _lama(op2: Any, modes: np.ndarray, lam: np.ndarray, title: str) -> Optional[np.ndarray]:
    """Generalised masses of the given modes from the LAMA table that matches them."""
    tables = list(getattr(op2, "eigenvalues", {}).items())
    best = None
    for key, tab in tables:
        gm = getattr(tab, "generalized_mass", None)
        mode_ids = getattr(tab, "mode", None)
        eigs = getattr(tab, "eigenvalues", None)
        if gm is None or mode_ids is None or eigs is None:
            continue
        index = {int(m): i for i, m in enumerate(np.asarray(mode_ids))}
        if not all(int(m) in index for m in modes):
            continue
        rows = np.array([index[int(m)] for m in modes])
        e = np.asarray(eigs, dtype=np.float64)[rows]
        scale = max(np.abs(lam).max(), 1e-30)
        if np.abs(e - lam).max() > 1e-5 * scale:
            continue
        g = np.asarray(gm, dtype=np.float64)[rows]
        if best is None or _text(key) == title:
            best = g
    return best


def _normalise(op2: Any, data: np.ndarray, modes: np.ndarray, lam: np.ndarray, path: str,
               meta: Dict[str, Any], peaks: Any) -> np.ndarray:
    gm = _lama(op2, modes, lam, meta["title"])
    if gm is not None:
        if not np.isfinite(gm).all() or (gm <= 0).any():
            raise InputError(f"path: {path}: non-positive generalised masses {gm[gm <= 0][:5].tolist()}")
        meta["generalised_mass_min"] = float(gm.min())
        meta["generalised_mass_max"] = float(gm.max())
        if np.abs(gm - 1.0).max() <= _MASS_TOL:
            meta["normalisation"] = "mass (generalised masses 1)"
            return data
        meta["normalisation"] = (f"re-normalised to mass: divided by sqrt(generalised mass "
                                 f"{gm.min():.4g}..{gm.max():.4g}) from LAMA")
        return data / np.sqrt(gm)[:, None, None]
    peak = peaks()  # max |component| of each whole mode (all points, also with nodes=)
    if peak.size and np.allclose(peak, 1.0, rtol=1e-5, atol=0):
        raise InputError(f"path: {path} has no generalised masses (no LAMA table) and every mode has "
                         "max |component| = 1: MAX-normalised shapes, which cannot be mass-normalised "
                         "without the mass matrix; rerun with NORM=MASS on the EIGRL card")
    meta["normalisation"] = "assumed mass (no generalised masses in file)"
    return data


# --------------------------------------------------------------------------------------------
# coordinate frames
# --------------------------------------------------------------------------------------------

def _to_rect(kind: str, x: np.ndarray) -> np.ndarray:
    """Local rectangular coordinates of points given in a frame of ``kind`` (R, C or S), (k, 3)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    if kind == "R":
        return x.copy()
    if kind == "C":
        r, th, z = x[:, 0], np.radians(x[:, 1]), x[:, 2]
        return np.column_stack([r * np.cos(th), r * np.sin(th), z])
    if kind == "S":
        r, th, ph = x[:, 0], np.radians(x[:, 1]), np.radians(x[:, 2])
        return np.column_stack([r * np.sin(th) * np.cos(ph), r * np.sin(th) * np.sin(ph), r * np.cos(th)])
    raise ValueError(kind)


def local_basis(kind: str, p: np.ndarray) -> np.ndarray:
    """Unit vectors of a frame's local axes at points ``p`` (k, 3) given in its rectangular
    coordinates: (k, 3, 3), columns (e1, e2, e3) = (x, y, z), (r, θ, z) or (r, θ, φ).

    On the axis of a cylindrical frame θ = 0 is used; at the origin or on the z axis of a
    spherical frame, θ and φ from ``arctan2`` of zeros (0).
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    k = p.shape[0]
    out = np.zeros((k, 3, 3))
    if kind == "R":
        out[:] = np.eye(3)
        return out
    th = np.arctan2(p[:, 1], p[:, 0])  # azimuth in the xy plane
    c, s = np.cos(th), np.sin(th)
    if kind == "C":
        out[:, 0, 0], out[:, 1, 0] = c, s
        out[:, 0, 1], out[:, 1, 1] = -s, c
        out[:, 2, 2] = 1.0
        return out
    if kind == "S":
        rho = np.hypot(p[:, 0], p[:, 1])
        pol = np.arctan2(rho, p[:, 2])  # Nastran θ: angle from z
        st, ct = np.sin(pol), np.cos(pol)
        cp, sp = c, s  # Nastran φ: azimuth
        out[:, :, 0] = np.column_stack([st * cp, st * sp, ct])
        out[:, :, 1] = np.column_stack([ct * cp, ct * sp, -st])
        out[:, :, 2] = np.column_stack([-sp, cp, np.zeros(k)])
        return out
    raise ValueError(kind)


class _Frames:
    """Origins and axes (in basic) of the coordinate systems, and grid positions in basic."""

    def __init__(self, coords: Mapping, nodes: Mapping) -> None:
        self.coords, self.nodes = coords, nodes
        self._frame: Dict[int, Tuple[str, np.ndarray, np.ndarray]] = {0: ("R", np.zeros(3), np.eye(3))}
        self._xyz: Dict[int, np.ndarray] = {}
        self._busy: set = set()

    def frame(self, cid: int) -> Tuple[str, np.ndarray, np.ndarray]:
        """(kind, origin (3,), axes (3, 3) columns = local x, y, z in basic)."""
        cid = int(cid)
        if cid in self._frame:
            return self._frame[cid]
        card = self.coords.get(cid)
        if card is None:
            raise InputError(f"path: coordinate system {cid} is used but not defined in the OP2")
        if ("C", cid) in self._busy:
            raise InputError(f"path: coordinate system {cid} is defined in a loop")
        self._busy.add(("C", cid))
        ctype = str(card.type)
        kind = ctype[-1]
        if ctype.startswith("CORD2"):
            rkind, ro, rax = self.frame(int(card.rid or 0))
            pts = _to_rect(rkind, np.array([card.e1, card.e2, card.e3], dtype=np.float64))
            a, b, c = (ro + rax @ q for q in pts)
        elif ctype.startswith("CORD1"):
            a, b, c = (self.grid_xyz(int(g)) for g in (card.g1, card.g2, card.g3))
        else:
            raise InputError(f"path: coordinate system {cid} of type {ctype} is not supported")
        ez = b - a
        ez = ez / np.linalg.norm(ez)
        ey = np.cross(ez, c - a)
        ey = ey / np.linalg.norm(ey)
        ex = np.cross(ey, ez)
        if kind not in "RCS":
            raise InputError(f"path: coordinate system {cid} of type {ctype} is not supported")
        self._frame[cid] = (kind, a, np.column_stack([ex, ey, ez]))
        self._busy.discard(("C", cid))
        return self._frame[cid]

    def grid_xyz(self, nid: int) -> np.ndarray:
        if nid in self._xyz:
            return self._xyz[nid]
        node = self.nodes.get(nid)
        if node is None:
            raise InputError(f"path: grid {nid} is referenced but not defined in the OP2 geometry")
        if ("G", nid) in self._busy:
            raise InputError(f"path: grid {nid} is located in a loop of coordinate systems")
        self._busy.add(("G", nid))
        kind, o, ax = self.frame(int(node.cp or 0))
        self._xyz[nid] = o + ax @ _to_rect(kind, np.asarray(node.xyz, dtype=np.float64))[0]
        self._busy.discard(("G", nid))
        return self._xyz[nid]

    def rotation(self, cid: int, xyz: np.ndarray) -> np.ndarray:
        """(k, 3, 3): basic components = R @ components in frame ``cid`` at basic points ``xyz``."""
        kind, o, ax = self.frame(cid)
        local = (np.asarray(xyz).reshape(-1, 3) - o) @ ax
        return ax[None] @ local_basis(kind, local)


def _frames_and_coordinates(op2: Any, ids: np.ndarray, gtypes: np.ndarray, data: np.ndarray,
                            table: str, params: Dict[str, Any], meta: Dict[str, Any]) -> Optional[np.ndarray]:
    """Rotate ``data`` in place to the basic frame; grid coordinates in basic (file units)."""
    nodes = getattr(op2, "nodes", {}) or {}
    coords = getattr(op2, "coords", {}) or {}
    grid = np.flatnonzero(gtypes == 1)
    if not nodes:
        meta["frames"] = "unknown (no grid geometry in the OP2): shapes taken as written"
        return None
    missing = [int(ids[i]) for i in grid if int(ids[i]) not in nodes]
    if missing:
        raise InputError(f"path: grids {missing[:5]} of the eigenvectors are not in the OP2 geometry, "
                         "so their output frames are unknown")
    frames = _Frames(coords, nodes)
    xyz = np.zeros((ids.size, 3))
    for i in grid:
        xyz[i] = frames.grid_xyz(int(ids[i]))
    cds = np.zeros(ids.size, dtype=np.int64)
    for i in grid:
        cds[i] = int(nodes[int(ids[i])].cd or 0)
    basic_output = table in _BASIC_TABLES or str(params.get("OUGCORD", "")).upper() == "BASIC"
    used = sorted(set(cds[cds != 0].tolist()))
    counts = {"R": 0, "C": 0, "S": 0}
    for cid in used:
        counts[frames.frame(cid)[0]] += 1
    meta["cd_frames_rectangular"] = counts["R"]
    meta["cd_frames_cylindrical"] = counts["C"]
    meta["cd_frames_spherical"] = counts["S"]
    meta["grids_in_local_cd_frames"] = int((cds != 0).sum())
    cps = {int(nodes[int(ids[i])].cp or 0) for i in grid}
    meta["cp_frames"] = len(cps - {0})
    if basic_output:
        meta["frames"] = f"output already in the basic frame ({table}{', OUGCORD=BASIC' if table not in _BASIC_TABLES else ''})"
    else:
        for cid in used:
            sel = np.flatnonzero(cds == cid)
            rot = frames.rotation(cid, xyz[sel])          # (k, 3, 3)
            for part in (slice(0, 3), slice(3, 6)):
                data[:, sel, part] = np.einsum("kij,mkj->mki", rot, data[:, sel, part])
        meta["frames"] = "rotated from each grid's CD frame to basic" if used else "all CD frames basic"
    return xyz


# --------------------------------------------------------------------------------------------
# DOF layout
# --------------------------------------------------------------------------------------------

def _element_nodes(elem: Any) -> Optional[List[int]]:
    try:  # rigid elements (RBE2, RBE3, RBAR...) before their cross-reference
        both = list(elem.independent_nodes) + list(elem.dependent_nodes)
        return [int(v) for v in both if v is not None]
    except Exception:
        pass
    for attr in ("node_ids", "nodes"):
        try:
            val = getattr(elem, attr)
        except Exception:
            continue
        if val is None:
            continue
        out = []
        for v in (val if isinstance(val, (list, tuple, np.ndarray)) else [val]):
            if isinstance(v, (list, tuple, np.ndarray)):
                out.extend(int(x) for x in v if x is not None)
            elif v is not None:
                out.append(int(getattr(v, "nid", v)))
        return out
    return None


def _solid_only_grids(op2: Any, ids: np.ndarray, gtypes: np.ndarray, data: np.ndarray,
                      meta: Dict[str, Any]) -> np.ndarray:
    """Mask of the points connected only to solid elements (translations only)."""
    mask = np.zeros(ids.size, dtype=bool)
    elements = getattr(op2, "elements", {}) or {}
    if not any(str(getattr(e, "type", "")) in _SOLID_TYPES for e in elements.values()):
        return mask
    solid: set = set()
    other: set = set()
    groups = [elements, getattr(op2, "rigid_elements", {}) or {}, getattr(op2, "masses", {}) or {},
              getattr(op2, "plotels", {}) or {}]
    for group in groups:
        for elem in group.values():
            try:
                nids = _element_nodes(elem)
            except Exception:
                nids = None
            if nids is None:
                if str(getattr(elem, "type", "")) in _SOLID_TYPES:
                    continue
                meta["solid_grids"] = "not determined (an element's grids could not be read)"
                return mask
            (solid if str(getattr(elem, "type", "")) in _SOLID_TYPES else other).update(nids)
    for mpcs in (getattr(op2, "mpcs", {}) or {}).values():
        for mpc in (mpcs if isinstance(mpcs, list) else [mpcs]):
            other.update(int(n) for n in getattr(mpc, "node_ids", []) if n is not None)
    only = solid - other
    if not only:
        return mask
    mask = np.isin(ids, np.fromiter(only, dtype=np.int64)) & (gtypes == 1)
    rot_nonzero = (data[:, :, 3:] != 0).any(axis=(0, 2))
    kept6 = mask & rot_nonzero
    if kept6.any():
        meta["solid_grids_with_rotations"] = int(kept6.sum())
    mask &= ~rot_nonzero
    meta["solid_only_grids"] = int(mask.sum())
    return mask


def _layout(ids: np.ndarray, gtypes: np.ndarray, data: np.ndarray,
            solid_only: np.ndarray) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Shapes (N, n) and dofs labels (N, 2), or None for the plain 6-per-node layout."""
    n_modes, n_pts, _ = data.shape
    ncomp = np.where(gtypes == 1, np.where(solid_only, 3, 6), 1)
    if (ncomp == 6).all():
        return data.reshape(n_modes, n_pts * 6).T.copy(), None
    keep = np.arange(6)[None, :] < ncomp[:, None]          # (n_pts, 6)
    shapes = data[:, keep].T.copy()                          # (N, n) in node-major order
    labels = np.column_stack([np.repeat(ids, ncomp), np.nonzero(keep)[1] + 1])
    return shapes, labels


# --------------------------------------------------------------------------------------------
# direct (memmap) reader of the eigenvector records
# --------------------------------------------------------------------------------------------

class _Records:
    """Physical Fortran records of an OP2 file: ``[n][n bytes][n]``."""

    def __init__(self, path: str) -> None:
        self.mm = np.memmap(path, dtype=np.uint8, mode="r")
        size = self.mm.size
        if size < 12:
            raise _Op2FormatError("file too short")
        first = bytes(self.mm[:4])
        for order in ("<", ">"):
            n = int(np.frombuffer(first, dtype=order + "i4")[0])
            if n in (4, 8):
                break
        else:
            raise _Op2FormatError("no leading 4- or 8-byte record")
        self.order = order
        self.ws = n  # word size in bytes: the first record is one word (the value 3)
        self.itype = np.dtype(order + ("i4" if n == 4 else "i8"))
        self.ftype = np.dtype(order + ("f4" if n == 4 else "f8"))
        lens: List[int] = []
        offs: List[int] = []
        pos = 0
        i4 = np.dtype(order + "i4")
        mm = self.mm
        while pos + 4 <= size:
            n = int(mm[pos:pos + 4].view(i4)[0])
            end = pos + 4 + n
            if n < 0 or end + 4 > size or int(mm[end:end + 4].view(i4)[0]) != n:
                raise _Op2FormatError(f"bad Fortran record marker at byte {pos}")
            offs.append(pos + 4)
            lens.append(n)
            pos = end + 4
        self.offs = np.asarray(offs, dtype=np.int64)
        self.lens = np.asarray(lens, dtype=np.int64)

    def word(self, i: int) -> int:
        """The value of a one-word record i (a marker or a count)."""
        if self.lens[i] != self.ws:
            raise _Op2FormatError(f"record {i} is not a single word")
        o = int(self.offs[i])
        return int(self.mm[o:o + self.ws].view(self.itype)[0])

    def is_word(self, i: int) -> bool:
        return i < self.lens.size and self.lens[i] == self.ws

    def ints(self, i: int) -> np.ndarray:
        o = int(self.offs[i])
        return self.mm[o:o + int(self.lens[i])].view(self.itype)

    def floats(self, i: int) -> np.ndarray:
        o = int(self.offs[i])
        return self.mm[o:o + int(self.lens[i])].view(self.ftype)

    def text(self, i: int, w0: int, w1: int) -> str:
        o = int(self.offs[i])
        raw = bytes(self.mm[o + w0 * self.ws:o + w1 * self.ws])
        if self.ws == 8:  # 64-bit: 4 characters in each 8-byte word? keep printable bytes
            raw = bytes(c for c in raw if 32 <= c < 127)
        return raw.decode("latin-1").strip()


def _memmap_subcases(path: str) -> Dict[int, Dict[str, Any]]:
    """Eigenvector tables found by walking the records: per subcase the modes and where their
    data records are (no data is read)."""
    try:
        rec = _Records(path)
        return _walk(rec, path)
    except _Op2FormatError as exc:
        raise InputError(f"path: the eigenvectors of {path} could not be located for a nodes= read "
                         f"({exc}); read all nodes (nodes=None) instead") from None


def _expect(rec: _Records, i: int, value: int) -> int:
    if not rec.is_word(i) or rec.word(i) != value:
        raise _Op2FormatError(f"expected marker {value} at record {i}")
    return i + 1


def _walk(rec: _Records, path: str) -> Dict[int, Dict[str, Any]]:
    out: Dict[int, Dict[str, Any]] = {}
    n = rec.lens.size
    ws = rec.ws
    i = 0
    while i < n - 2:
        # a table starts with a count of 2 and a two-word name
        if not (rec.is_word(i) and rec.word(i) == 2 and rec.lens[i + 1] == 2 * ws):
            i += 1
            continue
        name = rec.text(i + 1, 0, 2)[:8].strip()
        if name not in _EIGENVECTOR_TABLES:
            i += 2
            continue
        j = i + 2
        try:
            j = _expect(rec, j, -1)
            cnt = rec.word(j)
            j += 2                                 # count + header record
            j = _expect(rec, j, -2); j = _expect(rec, j, 1); j = _expect(rec, j, 0)
            cnt = rec.word(j); j += 2              # count + table name record
            k = -3
            j = _expect(rec, j, k); j = _expect(rec, j, 1); j = _expect(rec, j, 0)
            while True:
                cnt = rec.word(j)
                if cnt == 0:
                    j += 1
                    break
                if rec.lens[j + 1] != cnt * ws:
                    raise _Op2FormatError("record length differs from its count")
                ident_i = j + 1
                j += 2
                k -= 1
                j = _expect(rec, j, k); j = _expect(rec, j, 1); j = _expect(rec, j, 0)
                pieces = []
                while rec.is_word(j) and rec.word(j) > 0:
                    cnt = rec.word(j)
                    if rec.lens[j + 1] != cnt * ws:
                        raise _Op2FormatError("data record length differs from its count")
                    pieces.append(j + 1)
                    j += 2
                k -= 1
                j = _expect(rec, j, k); j = _expect(rec, j, 1); j = _expect(rec, j, 0)
                _add_subtable(rec, name, ident_i, pieces, out)
        except (_Op2FormatError, IndexError) as exc:
            raise _Op2FormatError(f"table {name}: {exc}") from None
        i = j
    for entry in out.values():
        order = np.argsort(entry["modes"], kind="stable")
        entry["modes"] = np.asarray(entry["modes"])[order]
        entry["eigenvalues"] = np.asarray(entry["eigenvalues"])[order]
        entry["pieces"] = [entry["pieces"][o] for o in order]
    return out


def _add_subtable(rec: _Records, name: str, ident_i: int, pieces: List[int],
                  out: Dict[int, Dict[str, Any]]) -> None:
    ints = rec.ints(ident_i)
    if ints.size < 146:
        raise _Op2FormatError("short IDENT record")
    table_code = int(ints[1])
    if table_code % 1000 != 7:      # not eigenvectors (e.g. displacements)
        return
    sort_code = table_code // 1000
    isub = int(ints[3])
    mode = int(ints[4])
    lam = float(rec.floats(ident_i)[5])
    format_code, num_wide = int(ints[8]), int(ints[9])
    is_complex = format_code in (2, 3) or num_wide != 8 or bool(sort_code & 1)
    if sort_code & 2:
        raise _Op2FormatError("SORT2 eigenvectors are not read directly")
    entry = out.get(isub)
    if entry is None:
        entry = out[isub] = {"table": name, "title": rec.text(ident_i, 50, 82),
                             "subtitle": rec.text(ident_i, 82, 114), "label": rec.text(ident_i, 114, 146),
                             "complex": is_complex, "modes": [], "eigenvalues": [], "pieces": [],
                             "rec": rec, "num_wide": num_wide}
    elif entry["table"] != name:
        return  # the same subcase in a second eigenvector table (e.g. BOUGV1 after OUGV1): first kept
    entry["complex"] = entry["complex"] or is_complex
    entry["modes"].append(mode)
    entry["eigenvalues"].append(lam)
    entry["pieces"].append(pieces)


def _gather(rec: _Records, pieces: List[int], words: np.ndarray, as_float: bool) -> np.ndarray:
    """Words at logical indices ``words`` of the logical record made of physical ``pieces``."""
    lens = rec.lens[pieces] // rec.ws
    starts = np.concatenate([[0], np.cumsum(lens)])
    if words.size and (words.max() >= starts[-1]):
        raise _Op2FormatError("word beyond the data record")
    seg = np.searchsorted(starts, words, side="right") - 1
    byte = rec.offs[pieces][seg] + (words - starts[seg]) * rec.ws
    raw = rec.mm[byte[:, None] + np.arange(rec.ws)[None, :]]
    return np.ascontiguousarray(raw).view(rec.ftype if as_float else rec.itype).reshape(words.shape)


def _memmap_peaks(path: str, vec: Dict[str, Any]) -> np.ndarray:
    """max |component| of each mode over all points, streamed one physical record at a time."""
    rec: _Records = vec["rec"]
    nw = vec["num_wide"]
    out = np.zeros(len(vec["pieces"]))
    for m, pieces in enumerate(vec["pieces"]):
        start = 0
        for p in pieces:
            vals = rec.floats(p)
            col = (start + np.arange(vals.size)) % nw
            sel = vals[col >= 2]
            if sel.size:
                out[m] = max(out[m], float(np.abs(sel).max()))
            start += vals.size
    return out


def _memmap_rows(path: str, vec: Dict[str, Any], node_list: List[int]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    rec: _Records = vec["rec"]
    nw = vec["num_wide"]
    want = np.asarray(node_list, dtype=np.int64)
    n_modes = len(vec["pieces"])
    data = np.empty((n_modes, want.size, 6))
    gtypes = None
    cols = np.arange(2, 8)
    positions = None
    try:
        for m, pieces in enumerate(vec["pieces"]):
            total = int(rec.lens[pieces].sum() // rec.ws)
            if total % nw:
                raise _Op2FormatError("data record is not a whole number of points")
            if positions is not None:
                got = _gather(rec, pieces, positions * nw, False) // 10
                if not np.array_equal(got, want):
                    positions = None
            if positions is None:
                # one column of ids (O(n_points) words), then the positions of the wanted ones
                all_ids = _gather(rec, pieces, np.arange(0, total, nw, dtype=np.int64), False) // 10
                order = np.argsort(all_ids, kind="stable")
                sorted_ids = all_ids[order]
                loc = np.searchsorted(sorted_ids, want)
                loc = np.minimum(loc, sorted_ids.size - 1)
                found = sorted_ids[loc] == want
                if not found.all():
                    unknown = want[~found]
                    err = InputError(f"nodes: {unknown.size} ids are not in the eigenvector table "
                                     f"(e.g. {unknown[:5].tolist()}); the file has {all_ids.size} points "
                                     f"({all_ids.min()}..{all_ids.max()})")
                    err.unknown_nodes = unknown.tolist()   # for callers that map ids back to their inputs
                    raise err
                positions = order[loc].astype(np.int64)
                del all_ids, order, sorted_ids
            base = positions * nw
            if gtypes is None:
                gtypes = _gather(rec, pieces, base + 1, False).astype(np.int64)
            data[m] = _gather(rec, pieces, (base[:, None] + cols[None, :]).reshape(-1), True).reshape(-1, 6)
    except _Op2FormatError as exc:
        raise InputError(f"path: the eigenvectors of {path} could not be read directly ({exc}); "
                         "read all nodes (nodes=None) instead") from None
    return want, gtypes, data
