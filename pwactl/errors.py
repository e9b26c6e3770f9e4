"""All exceptions pwactl raises, in one module.

The CLI maps them to exit codes: :class:`SpecError`, :class:`ResultFileError`
and :class:`CheckpointError` are bad input (exit 2); :class:`SolverError` is a
runtime failure (exit 1).  Library code never calls ``sys.exit``.
"""

from pwactl.geometry.errors import GeometryError, SolverError

__all__ = ["PwactlError", "SpecError", "ResultFileError", "CheckpointError",
           "GeometryError", "SolverError", "Interrupted", "SimulationError"]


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


class Interrupted(PwactlError, RuntimeError):
    """A run was stopped by SIGTERM/SIGINT after writing a valid checkpoint (exit 75)."""


class SimulationError(PwactlError, ValueError):
    """A closed-loop simulation cannot run: no continuous model, a state outside every
    mode's domain, chattering between modes, or an unusable simulation section."""
