"""``python -m edla_jax``: the ``edla-jax`` command line."""

import sys

from .cli import main

sys.exit(main())
