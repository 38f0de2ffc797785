"""Imports that wait for their first use.

qpsolvers (which brings every solver it finds, and scipy.sparse) and scipy took most of
``import dr_qp``'s time: about 1 s of 1.3 s on a loaded 2-core machine (``python -X importtime``).
A controller in pinv mode never needs qpsolvers, and scipy is needed only while a controller is
built (its neighbour pairs and rest distances), so :mod:`dr_qp.qp` holds qpsolvers through
:func:`lazy_module` and the other modules import scipy inside the functions that use it.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_module"]


def lazy_module(name: str) -> ModuleType:
    """The module ``name``, imported on its first attribute access (``importlib.util.LazyLoader``).

    An already imported module is returned as it is.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:  # not installed: let the import say so, now
        return importlib.import_module(name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
