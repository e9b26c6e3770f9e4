"""The result file's schema: version, identifying marker, group names and dtypes.

The layout itself is documented path by path in ``docs/hdf5-layout.md``; the
writer (:mod:`pwactl.store.writer`) and the reader (:mod:`pwactl.store.reader`)
take every name and dtype from here, so the two cannot drift apart.

Versioning: ``SCHEMA_VERSION`` is ``"MAJOR.MINOR"``.  A reader accepts any
file of the major versions in ``READABLE_MAJORS`` (minor versions only add
datasets or attributes, which an older reader ignores) and refuses every
other major version.  2.0 added the clipped law's input bounds
(``law/bound_*``): a 1.x reader would ignore them and evaluate the wrong
input, so the major version changed; this pwactl still reads 1.x files.  2.1 added a
phase's uncertain plant (``model/phases/NNN/uncertainty``; absent: nominal).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SCHEMA_VERSION", "READABLE_MAJORS", "FORMAT_MARKER", "STEP_DTYPE", "STEP_FIELDS", "STEP_ATTRIBUTE", "CHUNK_ROWS",
           "GZIP_LEVEL", "CHUNK_MIN_ROWS", "major_of", "group_name", "encode_str",
           "decode_str", "encode_str_array", "decode_str_array"]

SCHEMA_VERSION = "2.1"
"""Version of the layout written by this pwactl."""

READABLE_MAJORS = (1, 2)
"""Major schema versions this pwactl reads."""

FORMAT_MARKER = "pwactl-result"
"""Value of the root attribute ``format``: what makes an HDF5 file a pwactl result."""

STEP_FIELDS = ("step", "generated", "pruned", "merged", "pieces", "total_regions",
               "volume_fraction", "volume_method", "lps", "seconds")
"""Fields of one diagnostics row (:class:`pwactl.results.StepRow`), in order.  The field
``total_regions`` holds :attr:`StepRow.total_pieces` (pieces in layers 1..j, not law
regions); it keeps its schema-1 name so that every 1.x reader finds it."""

#: StepRow attribute of each stored field whose name differs
STEP_ATTRIBUTE = {"total_regions": "total_pieces"}

STEP_DTYPE = np.dtype([
    ("step", "<i8"), ("generated", "<i8"), ("pruned", "<i8"), ("merged", "<i8"),
    ("pieces", "<i8"), ("total_regions", "<i8"), ("volume_fraction", "<f8"),
    ("volume_method", "S16"), ("lps", "<i8"), ("seconds", "<f8"),
])
"""Compound dtype of the ``diagnostics`` dataset (fixed-length strings only)."""

CHUNK_ROWS = 4096
"""Row count of one chunk of the large (per-row / per-region) datasets."""

GZIP_LEVEL = 4
"""gzip compression level of chunked datasets."""

CHUNK_MIN_ROWS = 256
"""Datasets with fewer leading rows than this are stored contiguous (not chunked)."""

# Optional values (None in the model) are stored by absence: the attribute or
# dataset is simply not written.


def major_of(version: str) -> int:
    """Major number of a ``"MAJOR.MINOR"`` version string (``ValueError`` if malformed)."""
    head = str(version).split(".", 1)[0]
    return int(head)


def group_name(index: int) -> str:
    """Name of the ``index``-th member of an ordered collection (``"000"``, ``"001"``, ...)."""
    return f"{index:03d}"


def encode_str(text: str) -> np.bytes_:
    """A Python string as a fixed-length UTF-8 byte string (HDF5 fixed-length type)."""
    return np.bytes_(str(text).encode("utf-8"))


def decode_str(value) -> str:
    """Inverse of :func:`encode_str` (accepts bytes, numpy bytes or str)."""
    if isinstance(value, np.ndarray):
        value = value[()]
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode("utf-8")
    return str(value)


def encode_str_array(items) -> np.ndarray:
    """A sequence of strings as a fixed-length byte-string array (width >= 1)."""
    enc = [str(s).encode("utf-8") for s in items]
    width = max([1] + [len(e) for e in enc])
    return np.array(enc, dtype=f"S{width}").reshape(len(enc))


def decode_str_array(arr) -> tuple:
    """Inverse of :func:`encode_str_array`."""
    return tuple(bytes(v).decode("utf-8") for v in np.asarray(arr).reshape(-1))
