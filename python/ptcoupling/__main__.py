"""``python -m ptcoupling``: the same as the ``ptcoupling`` command."""

import sys

from .cli import main

sys.exit(main())
