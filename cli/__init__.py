"""The ``dr-qp`` command line, above the harness (:mod:`dr_qp_sim`) and the benchmarks (:mod:`dr_qp_bench`).

Installed as ``dr_qp_cli`` (the repository's ``cli/`` folder); ``dr-qp`` runs :func:`main`.
"""

from .main import EXIT_NOT_SUCCESSFUL, EXIT_USAGE, UsageError, build_parser, fold_config_from_args, main

__all__ = ["main", "build_parser", "fold_config_from_args", "UsageError", "EXIT_USAGE", "EXIT_NOT_SUCCESSFUL"]
