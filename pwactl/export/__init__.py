"""On-line controller: point location by binary search tree and C code export.

- :func:`build_search_tree` -> :class:`SearchTree` (``locate``, ``stats``)
- :func:`export_c` writes ``pwactl_controller.h`` / ``.c`` (``pwactl export``)
- :mod:`pwactl.export.c_build` compiles and binds exported code (tests, bench)
"""

from .c_export import ExportResult, export_c
from .search_tree import SearchTree, TreeStats
from .tree_builder import build_search_tree

__all__ = ["build_search_tree", "SearchTree", "TreeStats", "export_c", "ExportResult"]
