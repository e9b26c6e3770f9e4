"""The ahead-of-time build of the mp-QP solver's compiled functions gives the JIT's arrays.

Both builds compile the same numba functions; the solutions of ``pwactl mpqp`` in a
fresh process with each (``PWACTL_MPQP_KERNELS``) must be the same arrays, bit for bit.
The problems cover the polygon path (two parameters), the general path with LPs
(three and four parameters) and a degenerate drivetrain.  The build is made when the
package has none for its current sources (about a minute), as ``bench/mpqp.py`` does.
"""

from __future__ import annotations

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from pwactl.law.linear_mpc import condensed_mpqp
from pwactl.geometry.polytope import Polytope

_DATASETS = ("regions/rows", "regions/b", "regions/offsets", "K", "k", "Vq", "Vl", "Vc", "active")


def _random(seed, nth, nz, m):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((nz, nz))
    return (M @ M.T + 0.5 * np.eye(nz), rng.standard_normal(nz), rng.standard_normal((nz, nth)),
            rng.standard_normal((m, nz)), rng.uniform(0.5, 2.0, m), rng.standard_normal((m, nth)),
            Polytope.from_box(-np.ones(nth), np.ones(nth)))


def _problems():
    A3 = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    B3 = np.array([[0.1], [0.5], [1.0]])
    return {"di4": condensed_mpqp([[1, 1], [0, 1]], [[0.5], [1]], np.eye(2), 1.0, np.eye(2), 4,
                                  -5.0, 5.0, -1.0, 1.0),
            "triple4": condensed_mpqp(A3, B3, np.eye(3), 1.0, np.eye(3), 4, -5.0, 5.0, -1.0, 1.0),
            "random3": _random(3, 3, 3, 10), "random4": _random(6, 4, 5, 10)}


def _run(env_mode, npz, out):
    env = dict(os.environ, PWACTL_MPQP_KERNELS=env_mode)
    code = "import sys; from pwactl.cli import main; sys.exit(main())"
    subprocess.run([sys.executable, "-c", code, "mpqp", npz, "-o", out, "--json"], env=env,
                   check=True, capture_output=True, text=True)
    with h5py.File(out, "r") as h:
        return {k: h[k][...] for k in _DATASETS}


def _aot_is_current():
    code = "import pwactl.mpqp.compiled as c; print(c.KERNELS)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return r.stdout.split()[-1] == "aot"


@pytest.mark.slow
def test_aot_build_gives_the_jit_arrays(tmp_path):
    if not _aot_is_current():
        subprocess.run([sys.executable, "-m", "pwactl.mpqp.aot_build"], check=True,
                       capture_output=True)
    assert _aot_is_current()
    for name, (H, f, F, A, b, B, Th) in _problems().items():
        npz = str(tmp_path / f"{name}.npz")
        np.savez(npz, H=H, f=f, F=F, A=A, b=b, B=B, Ath=Th.A, bth=Th.b)
        aot = _run("aot", npz, str(tmp_path / f"{name}-aot.h5"))
        jit = _run("jit", npz, str(tmp_path / f"{name}-jit.h5"))
        assert aot["regions/offsets"].size > 3, name
        for key in _DATASETS:
            assert aot[key].shape == jit[key].shape and np.array_equal(aot[key], jit[key]), (name, key)


def test_unknown_kernel_mode_is_refused():
    env = dict(os.environ, PWACTL_MPQP_KERNELS="fast")
    r = subprocess.run([sys.executable, "-c", "import pwactl.mpqp"], env=env, capture_output=True,
                       text=True)
    assert r.returncode != 0 and "PWACTL_MPQP_KERNELS='fast'" in r.stderr
