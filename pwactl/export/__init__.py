"""On-line controller: C code export (``pwactl export``).

- :func:`export_c` writes ``pwactl_controller.h`` / ``.c`` from the search trees of
  :mod:`pwactl.locate` (``build_search_tree`` and ``SearchTree`` are re-exported here);
- :mod:`pwactl.export.c_build` compiles and binds exported code (tests, bench).
"""

from pwactl.locate import SearchTree, TreeStats, build_search_tree

from .c_export import ExportResult, export_c

__all__ = ["build_search_tree", "SearchTree", "TreeStats", "export_c", "ExportResult"]
