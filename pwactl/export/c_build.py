"""Compiling exported controller code: find a C compiler, build a shared library, bind it.

Used by the equivalence tests and the benchmark (never at export time).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess

import numpy as np

__all__ = ["find_c_compiler", "build_shared_library", "CController"]

C_FLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic")


def find_c_compiler():
    """Path of ``gcc`` (preferred) or ``cc``; ``None`` when neither is on PATH."""
    for name in ("gcc", "cc"):
        path = shutil.which(name)
        if path:
            return path
    return None


def build_shared_library(sources, out_path, compiler=None, extra_flags=()):
    """Compile ``sources`` into the shared library ``out_path`` (``-shared -fPIC -O2``).

    Returns the compiler's stderr (warnings).  Raises ``RuntimeError`` with
    the compiler output on failure.
    """
    compiler = compiler or find_c_compiler()
    if compiler is None:
        raise RuntimeError("no C compiler (gcc or cc) on PATH")
    cmd = [compiler, *C_FLAGS, "-shared", "-fPIC", *extra_flags, "-o", os.fspath(out_path),
           *[os.fspath(s) for s in sources]]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stderr}")
    return proc.stderr


class CController:
    """ctypes binding of ``pwactl_eval[suffix]`` / ``..._sequential`` in a shared library."""

    def __init__(self, library_path, n, m, suffix=""):
        self.lib = ctypes.CDLL(os.fspath(library_path))
        self.n, self.m = n, m
        dp = ctypes.POINTER(ctypes.c_double)
        self._fns = {}
        for kind, name in (("tree", f"pwactl_eval{suffix}"),
                           ("sequential", f"pwactl_eval{suffix}_sequential")):
            f = getattr(self.lib, name)
            f.argtypes = [dp, dp]
            f.restype = ctypes.c_int
            self._fns[kind] = f
        self.layer = getattr(self.lib, f"pwactl_layer{suffix}")
        self.layer.argtypes = [ctypes.c_int]
        self.layer.restype = ctypes.c_int
        self._in_target = getattr(self.lib, f"pwactl_in_target{suffix}")
        self._in_target.argtypes = [dp]
        self._in_target.restype = ctypes.c_int
        self._state_layer = getattr(self.lib, f"pwactl_state_layer{suffix}")
        self._state_layer.argtypes = [dp, ctypes.c_int]
        self._state_layer.restype = ctypes.c_int

    def state_layer(self, X, region):
        """``pwactl_state_layer(x, region)`` per row of ``X``: (N,) int64."""
        X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
        dp = ctypes.POINTER(ctypes.c_double)
        return np.array([self._state_layer(ctypes.cast(X.ctypes.data + 8 * self.n * i, dp),
                                           int(r)) for i, r in enumerate(region)], dtype=np.int64)

    def evaluate(self, X, kind="tree", fill=np.nan):
        """Call the C function per row of ``X``; returns ``(u (N, m), region (N,))``.

        ``u`` rows start as ``fill`` so that a -1 answer shows u was left untouched.
        """
        X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
        U = np.full((X.shape[0], self.m), fill, dtype=np.float64)
        reg = np.empty(X.shape[0], dtype=np.int64)
        f = self._fns[kind]
        dp = ctypes.POINTER(ctypes.c_double)
        xb = X.ctypes.data
        ub = U.ctypes.data
        for i in range(X.shape[0]):
            reg[i] = f(ctypes.cast(xb + 8 * self.n * i, dp), ctypes.cast(ub + 8 * self.m * i, dp))
        return U, reg
