"""Native save/load of modal bases and responses: ``.npz`` (numpy, never pickled) or HDF5 (h5py).

The suffix of ``path`` chooses the format: ``.npz``, or ``.h5`` / ``.hdf5`` (needs the ``hdf5``
extra, ``pip install ptcoupling[hdf5]``). Everything is kept bit for bit, so a model built on a
loaded basis gives exactly the results of the original.

Layout (both formats):

- a format name (``"ptcoupling.ModalBasis"`` or ``"ptcoupling.Response"``) and a version, and
  the non-array content (row layout, selection, metadata, method, ...) as one JSON text: in
  ``.npz`` the unicode array ``__ptcoupling__`` (no object arrays, so ``np.load`` runs with
  ``allow_pickle=False``), in HDF5 the root attributes ``format``, ``version`` and ``meta``;
- one array (``.npz`` member, or HDF5 dataset at the root, chunked when not empty) per
  numeric attribute: ``shapes``, ``frequencies``, ``beta_diag`` or ``beta_full``, ``node_ids``
  or ``dofs``, ``coordinates``, ``residuals``, ``residual`` (the residual-vector mask), ``residual_dofs``,
  ``frame_energy``, ``kept_modes`` for a basis; ``frequencies``,
  ``powertrain``, ``modal``, ``outputs``, ``output_labels`` (k, 2), ``mount_forces``,
  ``mount_axes``, ``converged``, ``terms``, ``field``, ``spectral_radius`` for a response
  (absent when None).

A file that is not one of these (another program's ``.npz``/``.h5``, a newer version, a
truncated or corrupted file, pickled object arrays) is refused with an :class:`~ptcoupling.InputError`
naming ``path``.
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .._files import replaced_atomically
from ..errors import InputError

#: Format names and the version written (files of a higher version are refused).
BASIS_FORMAT = "ptcoupling.ModalBasis"
RESPONSE_FORMAT = "ptcoupling.Response"
VERSION = 1
_META_KEY = "__ptcoupling__"
_SUFFIXES = {".npz": "npz", ".h5": "h5", ".hdf5": "h5"}


# -- helpers -----------------------------------------------------------------------------------
def _path(path: Any) -> Tuple[str, str]:
    """``path`` as a str and its format ("npz" or "h5")."""
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)):
        raise InputError(f"path: expected a file name (str or os.PathLike), got {type(path).__name__}")
    text = os.fspath(path)
    suffix = os.path.splitext(text)[1].lower()
    kind = _SUFFIXES.get(suffix)
    if kind is None:
        raise InputError(f"path: unknown suffix {suffix or '(none)'!r} of {text!r}; expected .npz, .h5 or .hdf5")
    return text, kind


def _h5py() -> Any:
    try:
        import h5py
    except ImportError:
        raise ImportError("reading and writing .h5/.hdf5 files needs h5py: pip install ptcoupling[hdf5]") from None
    return h5py


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not a plain str/number/bool value")


def _dump(meta: Dict[str, Any], name: str) -> str:
    try:
        return json.dumps(meta, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: cannot be saved ({exc})") from None


def _write(path: str, kind: str, fmt: str, meta: Dict[str, Any], arrays: Dict[str, np.ndarray]) -> None:
    meta = dict(meta, format=fmt, version=VERSION)
    text = _dump(meta, "metadata")
    if kind == "npz":
        members = {name: np.asarray(a) for name, a in arrays.items()}
        members[_META_KEY] = np.array(text)          # a unicode array, not an object array
        with replaced_atomically(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **members)
        return
    h5py = _h5py()
    with replaced_atomically(path) as tmp, h5py.File(tmp, "w") as fh:
        fh.attrs["format"] = fmt
        fh.attrs["version"] = VERSION
        fh.attrs["meta"] = text
        for name, a in arrays.items():
            a = np.asarray(a)
            chunked = a.ndim > 0 and a.size > 0
            fh.create_dataset(name, data=a, chunks=True if chunked else None)


def _read(path: Any, fmt: str) -> Tuple[str, Dict[str, Any], Dict[str, np.ndarray]]:
    """(path, meta, arrays) of a file written by :func:`_write` with format ``fmt``."""
    text, kind = _path(path)
    if not os.path.isfile(text):
        raise InputError(f"path: no such file {text!r}")
    if kind == "npz":
        meta_text, arrays = _read_npz(text)
    else:
        meta_text, arrays = _read_h5(text)
    if meta_text is None:
        raise InputError(f"path: {text!r} was not written by ptcoupling (no {fmt} format key)")
    try:
        meta = json.loads(meta_text)
    except (TypeError, ValueError):
        raise InputError(f"path: {text!r} has a corrupted ptcoupling header") from None
    if not isinstance(meta, dict):
        raise InputError(f"path: {text!r} has a corrupted ptcoupling header")
    found = meta.get("format")
    if found != fmt:
        raise InputError(f"path: {text!r} holds {found!r}, not a {fmt}"
                         + (" (use the matching load function)" if str(found).startswith("ptcoupling.") else ""))
    version = meta.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise InputError(f"path: {text!r} has an invalid format version {version!r}")
    if version > VERSION:
        raise InputError(f"path: {text!r} is format version {version}, newer than this ptcoupling reads "
                         f"({VERSION}); upgrade ptcoupling")
    for name, a in arrays.items():
        if a.dtype.kind not in "biufc":
            raise InputError(f"path: {text!r} member {name!r} has dtype {a.dtype}, not numeric")
    return text, meta, arrays


#: The most a member may expand from the bytes the file stores for it to the bytes its header
#: declares. ptcoupling writes its members uncompressed (1×); compressed files from elsewhere
#: shrink real data a few times at most. A small file declaring a huge array (a zip bomb, an
#: HDF5 dataset of unallocated chunks) is refused before anything is allocated.
MAX_EXPANSION = 1000


def _physical_memory() -> Optional[int]:
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None


def _check_declared(path: str, members: List[Tuple[str, int, int]]) -> None:
    """Refuses members (name, declared bytes, stored bytes) that declare more than the file can
    hold, or than the machine has memory for, before they are read."""
    for name, declared, stored in members:
        if declared > MAX_EXPANSION * stored + (1 << 20):
            raise InputError(f"path: {path!r} member {name!r} declares {declared / 2**30:.3g} GiB but the file "
                             f"stores {stored} bytes for it (a corrupted or hostile file); not read")
    total, memory = sum(d for _, d, _ in members), _physical_memory()
    if memory is not None and total > memory:
        raise InputError(f"path: {path!r} declares {total / 2**30:.3g} GiB of arrays, more than this machine's "
                         f"{memory / 2**30:.3g} GiB of memory; not read")


def _npz_declared(path: str, archive: zipfile.ZipFile) -> List[Tuple[str, int, int]]:
    """(name, declared bytes, stored bytes) of each .npy member, from its header alone."""
    out = []
    for info in archive.infolist():
        if not info.filename.endswith(".npy"):
            continue
        with archive.open(info) as member:
            version = np.lib.format.read_magic(member)
            read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, _, dtype = read(member)
        count = 1
        for extent in shape:
            count *= int(extent)
        out.append((info.filename[:-4], count * dtype.itemsize, info.compress_size))
    return out


def _read_npz(path: str) -> Tuple[Optional[str], Dict[str, np.ndarray]]:
    # The file is opened here so that it is closed whatever np.load raises.
    with open(path, "rb") as fh:
        try:
            data = np.load(fh, allow_pickle=False)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise InputError(f"path: {path!r} is not an .npz archive written by ptcoupling "
                             f"({type(exc).__name__}: {exc})") from None
        if not hasattr(data, "files"):         # an .npy array named .npz
            raise InputError(f"path: {path!r} is an .npy array, not an .npz archive written by ptcoupling")
        try:
            _check_declared(path, _npz_declared(path, data.zip))
        except InputError:
            data.close()
            raise
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError) as exc:
            data.close()
            raise InputError(f"path: {path!r} is a corrupted .npz archive ({type(exc).__name__}: {exc})") from None
        try:
            with data:
                arrays = {name: data[name] for name in data.files}
        except ValueError as exc:
            if "pickle" in str(exc):
                raise InputError(f"path: {path!r} holds pickled object arrays, which are never loaded") from None
            raise InputError(f"path: {path!r} is a corrupted .npz archive ({exc})") from None
        except (OSError, EOFError, zipfile.BadZipFile, KeyError, RuntimeError) as exc:
            raise InputError(f"path: {path!r} is a corrupted .npz archive ({type(exc).__name__}: {exc})") from None
    meta = arrays.pop(_META_KEY, None)
    if meta is None:
        return None, arrays
    if meta.dtype.kind != "U" or meta.ndim != 0:
        raise InputError(f"path: {path!r} has a corrupted ptcoupling header")
    return str(meta[()]), arrays


def _read_h5(path: str) -> Tuple[Optional[str], Dict[str, np.ndarray]]:
    h5py = _h5py()
    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"path: {path!r} is not a readable HDF5 file ({exc})") from None
    try:
        with fh:
            meta = fh.attrs.get("meta")
            if meta is None:
                return None, {}
            if isinstance(meta, bytes):
                meta = meta.decode("utf-8", errors="replace")
            if not isinstance(meta, str):
                raise InputError(f"path: {path!r} has a corrupted ptcoupling header")
            arrays = {}
            items = list(fh.items())
            for name, item in items:
                if not isinstance(item, h5py.Dataset):
                    raise InputError(f"path: {path!r} has an unexpected group {name!r}")
            _check_declared(path, [(name, int(np.prod(item.shape, dtype=object)) * item.dtype.itemsize,
                                    int(item.id.get_storage_size())) for name, item in items])
            for name, item in items:
                arrays[name] = item[()]
                if not isinstance(arrays[name], np.ndarray):
                    arrays[name] = np.asarray(arrays[name])
            return meta, arrays
    except InputError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise InputError(f"path: {path!r} is a corrupted HDF5 file ({type(exc).__name__}: {exc})") from None


def _get(arrays: Dict[str, np.ndarray], name: str, path: str, kind: str, ndim: int,
         required: bool = True) -> Optional[np.ndarray]:
    a = arrays.get(name)
    if a is None:
        if required:
            raise InputError(f"path: {path!r} lacks {name!r}")
        return None
    if a.ndim != ndim or (kind == "f" and a.dtype.kind != "f") or (kind == "c" and a.dtype.kind not in "fc") \
            or (kind == "i" and a.dtype.kind not in "iu") or (kind == "b" and a.dtype.kind != "b"):
        raise InputError(f"path: {path!r} member {name!r} has shape {a.shape} and dtype {a.dtype}, "
                         f"expected {ndim}-D {dict(f='float', c='complex', i='integer', b='bool')[kind]}")
    return a


# -- bases -------------------------------------------------------------------------------------
def save_basis(basis: Any, path: Any) -> None:
    """Save a :class:`~ptcoupling.ModalBasis` to ``.npz`` (numpy, no pickle) or ``.h5``/``.hdf5``.

    Keeps the shapes, frequencies, the damping as given (diagonal β or full β, bit for bit),
    the row labels (``nodes`` or ``dofs`` layout), coordinates, residuals, the residual-vector
    mask ``residual`` (when any column is one), ``residual_dofs``, ``frame_energy``, ``kept_modes``,
    ``selection`` and ``metadata`` (plain str/number/bool values; nested lists and dicts of
    them are kept too).

    Raises
    ------
    InputError
        ``basis`` is not a ModalBasis, ``path`` has an unknown suffix, or ``metadata`` holds
        values that are not plain.
    ImportError
        ``.h5`` without h5py (``pip install ptcoupling[hdf5]``).
    """
    from ..basis import ModalBasis
    if not isinstance(basis, ModalBasis):
        raise InputError(f"basis: expected a ptcoupling.ModalBasis, got {type(basis).__name__}")
    text, kind = _path(path)
    layout = basis.layout
    arrays: Dict[str, np.ndarray] = {"shapes": basis.shapes, "frequencies": basis.frequencies}
    if basis.is_diagonal_damping:
        arrays["beta_diag"] = basis.modal_damping_diagonal()
    else:
        arrays["beta_full"] = basis.modal_damping_matrix()
    arrays["node_ids" if layout == "nodes" else "dofs"] = basis.node_ids if layout == "nodes" else basis.dofs
    for name in ("coordinates", "residuals", "kept_modes", "residual_dofs", "frame_energy"):
        value = getattr(basis, name)
        if value is not None:
            arrays[name] = np.asarray(value)
    if basis.residual.any():
        arrays["residual"] = np.asarray(basis.residual)
    meta = {"layout": layout, "selection": basis.selection, "metadata": basis.metadata}
    _dump(basis.metadata, "basis.metadata")
    _write(text, kind, BASIS_FORMAT, meta, arrays)


def load_basis(path: Any) -> Any:
    """Load a basis written by :func:`save_basis` (or :meth:`ptcoupling.ModalBasis.save`).

    Raises
    ------
    InputError
        ``path`` missing, of an unknown suffix, not written by ptcoupling, of a newer format
        version, corrupted, or holding pickled data (never loaded).
    """
    from ..basis import ModalBasis
    text, meta, arrays = _read(path, BASIS_FORMAT)
    shapes = _get(arrays, "shapes", text, "f", 2)
    freqs = _get(arrays, "frequencies", text, "f", 1)
    diag = _get(arrays, "beta_diag", text, "f", 1, required=False)
    full = _get(arrays, "beta_full", text, "f", 2, required=False)
    if (diag is None) == (full is None):
        raise InputError(f"path: {text!r} must hold exactly one of 'beta_diag' and 'beta_full'")
    layout = meta.get("layout")
    if layout == "nodes":
        labels = {"nodes": _get(arrays, "node_ids", text, "i", 1)}
    elif layout == "dofs":
        labels = {"dofs": _get(arrays, "dofs", text, "i", 2)}
    else:
        raise InputError(f"path: {text!r} has an unknown row layout {layout!r}")
    coordinates = _get(arrays, "coordinates", text, "f", 2, required=False)
    residuals = _get(arrays, "residuals", text, "f", 1, required=False)
    kept = _get(arrays, "kept_modes", text, "i", 1, required=False)
    residual = _get(arrays, "residual", text, "b", 1, required=False)
    residual_dofs = _get(arrays, "residual_dofs", text, "i", 2, required=False)
    frame_energy = _get(arrays, "frame_energy", text, "f", 1, required=False)
    selection = meta.get("selection")
    metadata = meta.get("metadata", {})
    if (selection is not None and not isinstance(selection, str)) or not isinstance(metadata, dict):
        raise InputError(f"path: {text!r} has a corrupted ptcoupling header")
    n = shapes.shape[1]
    try:
        if diag is not None and diag.shape != (n,):
            raise InputError(f"beta_diag: expected shape ({n},), got {diag.shape}")
        # β exactly as saved: the full matrix, or the diagonal in rad/s (not recomputed from ζ).
        basis = ModalBasis(shapes, freqs, damping_matrix=full if full is not None else diag,
                           coordinates=coordinates, residual=residual, **labels)
    except InputError as exc:
        raise InputError(f"path: {text!r} holds an invalid basis ({exc})") from None
    if residuals is not None and (residuals.shape != (n,) or not np.isfinite(residuals).all()):
        raise InputError(f"path: {text!r} has residuals of shape {residuals.shape} (expected ({n},), finite)")
    if kept is not None and (kept.shape != (n,) or (kept < -1).any()):
        raise InputError(f"path: {text!r} has kept_modes of shape {kept.shape} (expected ({n},), indices >= -1)")
    if residual_dofs is not None and (residual_dofs.ndim != 2 or residual_dofs.shape[1] != 2
                                      or ((residual_dofs[:, 1] < 1) | (residual_dofs[:, 1] > 6)).any()):
        raise InputError(f"path: {text!r} has residual_dofs of shape {residual_dofs.shape} "
                         f"(expected (r, 2) node, component 1..6)")
    basis.residuals = residuals
    basis.kept_modes = None if kept is None else kept.astype(np.int64, copy=False)
    try:
        basis.residual_dofs = residual_dofs
        basis.frame_energy = frame_energy
    except InputError as exc:
        raise InputError(f"path: {text!r} holds an invalid basis ({exc})") from None
    basis.selection = selection
    basis.metadata = metadata
    return basis


# -- responses ---------------------------------------------------------------------------------
def _no_radius() -> np.ndarray:
    raise InputError("spectral_radius: not saved with this response (it had not been computed before "
                     "Response.save); recompute it with CoupledModel.spectral_radius(response.frequencies)")


def save_response(response: Any, path: Any) -> None:
    """Save a :class:`~ptcoupling.Response` to ``.npz`` (no pickle) or ``.h5``/``.hdf5``.

    Keeps every array (with the trailing load-case axis of :meth:`ptcoupling.CoupledModel.load_cases`),
    ``output_labels``, the mount axes, ``method``, ``converged``/``terms`` (or None),
    ``field`` when present, and the spectral radius when it was computed (accessed) before
    saving; it is not computed here.

    Raises
    ------
    InputError
        ``response`` is not a Response or ``path`` has an unknown suffix.
    ImportError
        ``.h5`` without h5py (``pip install ptcoupling[hdf5]``).
    """
    from ..response import Response
    if not isinstance(response, Response):
        raise InputError(f"response: expected a ptcoupling.Response, got {type(response).__name__}")
    text, kind = _path(path)
    labels = np.asarray(response.output_labels, dtype=np.int64).reshape(-1, 2)
    arrays: Dict[str, np.ndarray] = {
        "frequencies": response.frequencies, "powertrain": response.powertrain, "outputs": response.outputs,
        "output_labels": labels, "mount_forces": response.mount_forces, "mount_axes": response._mount_axes}
    optional = {"modal": response.modal, "converged": response.converged, "terms": response.terms,
                "field": response.field, "spectral_radius": response._spectral_radius}
    arrays.update({name: np.asarray(v) for name, v in optional.items() if v is not None})
    if not isinstance(response.method, str):
        raise InputError(f"response: method must be a str, got {type(response.method).__name__}")
    _write(text, kind, RESPONSE_FORMAT, {"method": response.method}, arrays)


def load_response(path: Any) -> Any:
    """Load a response written by :func:`save_response` (or :meth:`ptcoupling.Response.save`).

    Without a saved spectral radius, ``.spectral_radius`` of the loaded response raises an
    :class:`~ptcoupling.InputError` (the model is not saved with it).

    Raises
    ------
    InputError
        ``path`` missing, of an unknown suffix, not written by ptcoupling, of a newer format
        version, corrupted, or holding pickled data (never loaded).
    """
    from ..response import Response
    text, meta, arrays = _read(path, RESPONSE_FORMAT)
    method = meta.get("method")
    if not isinstance(method, str):
        raise InputError(f"path: {text!r} has a corrupted ptcoupling header (method)")
    f = _get(arrays, "frequencies", text, "f", 1)
    pt = arrays.get("powertrain")
    if pt is None:
        raise InputError(f"path: {text!r} lacks 'powertrain'")
    cases = pt.ndim == 3
    extra = 1 if cases else 0
    pt = _get(arrays, "powertrain", text, "c", 2 + extra)
    out = _get(arrays, "outputs", text, "c", 2 + extra)
    labels = _get(arrays, "output_labels", text, "i", 2)
    forces = _get(arrays, "mount_forces", text, "c", 3 + extra)
    axes = _get(arrays, "mount_axes", text, "f", 3)
    modal = _get(arrays, "modal", text, "c", 2 + extra, required=False)
    converged = _get(arrays, "converged", text, "b", 1, required=False)
    terms = _get(arrays, "terms", text, "i", 1, required=False)
    field = _get(arrays, "field", text, "c", 2, required=False)
    radius = _get(arrays, "spectral_radius", text, "f", 1, required=False)
    nf = f.size
    n_cases = pt.shape[2] if cases else None
    tail = (n_cases,) if cases else ()
    k, nm = labels.shape[0], axes.shape[0]
    expected = {"powertrain": (pt, (nf, 6) + tail), "outputs": (out, (nf, k) + tail),
                "output_labels": (labels, (k, 2)), "mount_forces": (forces, (nf, nm, 3) + tail),
                "mount_axes": (axes, (nm, 3, 3))}
    if modal is not None:
        expected["modal"] = (modal, (nf, modal.shape[1]) + tail)
    for name, a in (("converged", converged), ("terms", terms), ("spectral_radius", radius)):
        if a is not None:
            expected[name] = (a, (nf,))
    if field is not None:
        expected["field"] = (field, (nf, field.shape[1]))
    for name, (a, shape) in expected.items():
        if a.shape != shape:
            raise InputError(f"path: {text!r} member {name!r} has shape {a.shape}, expected {shape}")
    # What derives from them (velocity, acceleration, local forces) would be silently wrong.
    if not np.isfinite(f).all() or (f < 0).any():
        raise InputError(f"path: {text!r} member 'frequencies' holds negative or non-finite values")
    if not np.isfinite(axes).all():
        raise InputError(f"path: {text!r} member 'mount_axes' holds non-finite values")
    # Rotations: the local forces are Rᵀ f, meaningless for any other matrix.
    if axes.size and np.abs(np.einsum("mji,mjk->mik", axes, axes) - np.eye(3)).max() > 1e-9:
        raise InputError(f"path: {text!r} member 'mount_axes' holds a matrix that is not orthonormal")
    valid = (labels[:, 1] >= 1) & (labels[:, 1] <= 6)
    if not valid.all():
        bad = labels[~valid][0]
        raise InputError(f"path: {text!r} member 'output_labels' has component {int(bad[1])} (node {int(bad[0])}), expected 1..6")
    label_list = [(int(a), int(b)) for a, b in labels]
    response = Response(frequencies=f, powertrain=pt, modal=modal, outputs=out, output_labels=label_list,
                        mount_forces=forces, mount_axes=axes, method=method, converged=converged,
                        terms=None if terms is None else terms.astype(np.int64, copy=False),
                        spectral_radius=_no_radius)
    response._spectral_radius = radius
    response.field = field
    return response


__all__ = ["save_basis", "load_basis", "save_response", "load_response", "BASIS_FORMAT", "RESPONSE_FORMAT",
           "VERSION"]
