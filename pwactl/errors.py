"""All exceptions pwactl raises, in one module.

:data:`EXIT_CODES` maps each to the command line's exit code: bad input 2 (a spec, a
result file, a run directory, a geometry request that is not defined), a runtime failure 1
(a solver, a worker process), an interrupted run 75.  Library code never calls
``sys.exit``.
"""

from pwactl.geometry.errors import GeometryError, SolverError

__all__ = ["PwactlError", "SpecError", "ResultFileError", "CheckpointError",
           "GeometryError", "SolverError", "Interrupted", "SimulationError", "ClusterError", "WorkerDied", "EXIT_CODES", "exit_code"]


class PwactlError(Exception):
    """Base class of pwactl's own input errors."""


class SpecError(PwactlError, ValueError):
    """A spec file is invalid.

    Parameters
    ----------
    file : str
        Path of the spec file.
    key : str
        TOML key path, e.g. ``phases.approach.target[2]``.
    message : str
        What was expected and what was found.
    line : int, optional
        Line number in the file where the key is defined, when known.
    """

    def __init__(self, file, key, message, line=None):
        self.file = str(file)
        self.key = key
        self.message = message
        self.line = line
        super().__init__(str(self))

    def __str__(self):
        where = self.file if self.line is None else f"{self.file}:{self.line}"
        return f"{where}: {self.key}: {self.message}" if self.key else f"{where}: {self.message}"


class ResultFileError(PwactlError, ValueError):
    """A result (HDF5) file is missing, truncated, of an unknown schema or not a pwactl file."""


class CheckpointError(PwactlError, ValueError):
    """A run directory cannot be resumed (changed spec, other major version, damaged checkpoint)."""


class OutputError(PwactlError, OSError):
    """An output path cannot take the file: it is a directory, or its directory cannot be
    made (a file stands in the way, no permission)."""


class Interrupted(PwactlError, RuntimeError):
    """A run was stopped by SIGTERM/SIGINT after writing a valid checkpoint (exit 75)."""


class SimulationError(PwactlError, ValueError):
    """A closed-loop simulation cannot run: no continuous model, a state outside every
    mode's domain, chattering between modes, or an unusable simulation section."""


class ClusterError(PwactlError, RuntimeError):
    """A dask cluster cannot be used: its scheduler file never appears, its scheduler does
    not answer, no worker connects, or both an address and a file are given."""


class WorkerDied(RuntimeError):
    """A worker process ended in the middle of a batch (killed, out of memory): a runtime
    failure (exit 1).  The run directory holds the last checkpoint."""


#: (class, exit code, what the one-line message starts with); the first match wins.
EXIT_CODES = ((Interrupted, 75, ""), (PwactlError, 2, "error: "), (GeometryError, 2, "error: "),
              (SolverError, 1, "solver failure: "), (WorkerDied, 1, "failure: "))


def exit_code(exc):
    """``(exit code, message prefix)`` of an exception, or None for one that is a bug."""
    for cls, code, prefix in EXIT_CODES:
        if isinstance(exc, cls):
            return code, prefix
    return None
