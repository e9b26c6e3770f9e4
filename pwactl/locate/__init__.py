"""Point location in a law's regions: the binary search tree, its construction and its
compiled evaluation.

- :func:`build_search_tree` -> :class:`SearchTree` (``locate``, ``stats``), built from
  region vertices (:mod:`.tree_vertices`), no LP in the splitting (:mod:`.tree_builder`);
- :mod:`.tree_kernel`: the compiled (numba) descent that ``ctrl.evaluate`` uses and that
  the exported C code (:mod:`pwactl.export`) mirrors;
- :mod:`.hyperplanes`: the pool of distinct hyperplanes the tables refer to;
- :mod:`.frame`: the coordinates containment is tested in (the problem's scaled ones);
- :mod:`.inputs`: the admissible inputs at a state and the projection onto them.

The answers are those of the sequential first-hit search
(:func:`pwactl.law.point_location.locate_sequential`): lowest layer wins, -1 outside.
"""

from .search_tree import SearchTree, TreeStats
from .build import build_search_tree

__all__ = ["build_search_tree", "SearchTree", "TreeStats"]
