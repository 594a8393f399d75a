"""The ``edla-jax`` command line: read a config, call the job, write the files, draw.

Every command is a thin layer over :mod:`edla_jax.jobs`: it validates the config (exit
status 2 and one line naming the key on bad input, before anything is written), runs the
job, writes its files atomically (:class:`edla_jax.io.ResultWriter`) and draws its figures
(:mod:`edla_jax.plots`). Nothing imports this package but ``python -m edla_jax`` and the
``edla-jax`` console script.
"""

from .main import build_parser as build_parser
from .main import main as main
