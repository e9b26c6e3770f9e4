"""The HDF5 result file: one writer, one reader, one schema (see ``docs/hdf5-layout.md``)."""

from pwactl.store.reader import StoredResult, open_result, read_result
from pwactl.store.schema import SCHEMA_VERSION
from pwactl.store.writer import write_checks, write_result

__all__ = ["SCHEMA_VERSION", "StoredResult", "open_result", "read_result", "write_checks",
           "write_result"]
