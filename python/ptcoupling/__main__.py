"""``python -m ptcoupling``: the same as the ``ptcoupling`` command."""

import sys

from .cli import main

# Guarded: the worker processes of a local Dask cluster (`ptcoupling sweep --workers N`) import
# the main module again, and must not run the command themselves.
if __name__ == "__main__":
    sys.exit(main())
