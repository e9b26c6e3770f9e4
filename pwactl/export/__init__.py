"""On-line controller: C code export (``pwactl export``).

- :func:`export_c` writes ``pwactl_controller.h`` / ``.c`` from the search trees of
  :mod:`pwactl.locate` (``build_search_tree`` and ``SearchTree`` are re-exported here);
- :mod:`pwactl.export.c_build` compiles and binds exported code (tests, bench).

``pwactl.export(ctrl, DIR)`` calls :func:`export_c`: this package is also the top-level
function of that name, which importing it (``pwactl.export.c_build``, the CLI) would
otherwise replace by the module.
"""

import sys
import types

from pwactl.locate import SearchTree, TreeStats, build_search_tree

from .c_export import ExportResult, export_c

__all__ = ["build_search_tree", "SearchTree", "TreeStats", "export_c", "ExportResult"]


class _CallableModule(types.ModuleType):
    def __call__(self, *args, **kwargs):
        return export_c(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
