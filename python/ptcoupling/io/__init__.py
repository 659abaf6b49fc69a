"""Readers and writers of modal bases and responses.

- :mod:`ptcoupling.io.op2`: Nastran SOL 103 OP2 files (extra ``nastran``: pyNastran).
- :mod:`ptcoupling.io.uff`: Universal Files, datasets 15/2411, 55 and 58 (extra ``uff``: pyuff).
- :mod:`ptcoupling.io.native`: ``.npz`` (never pickled) and HDF5 (extra ``hdf5``: h5py).

Each module imports its library on first use, so ``import ptcoupling`` needs numpy and scipy only.
"""

from .op2 import NonSIUnitsWarning  # noqa: E402  (numpy only; pyNastran loads on first read)

__all__ = ["NonSIUnitsWarning"]
