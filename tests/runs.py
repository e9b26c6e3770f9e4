"""Running the command as a user does, and comparing result files: shared by the tests of
checkpoints, --resume and SLURM (a helper module like strategies.py, not a test module)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "pwa_sincos.toml"
# timing-dependent entries: never equal between runs
VOLATILE = ("created", "seconds", "updated")


def _pwactl(*args):
    return [sys.executable, "-c", "from pwactl.cli import main; main()", *map(str, args)]


def _arrays(path):
    out = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            data = obj[()]
            if data.dtype.names:  # compound table: drop the timing column
                data = {k: data[k] for k in data.dtype.names if k not in VOLATILE}
            out[name] = data
        for k, v in obj.attrs.items():
            if k not in VOLATILE:
                out[f"{name}@{k}"] = v
    with h5py.File(path, "r") as h:
        h.visititems(visit)
    return out


def _assert_same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if "source" in k:
            continue
        va, vb = a[k], b[k]
        if isinstance(va, dict):
            for c in va:
                np.testing.assert_array_equal(va[c], vb[c], err_msg=f"{k}.{c}")
        else:
            np.testing.assert_array_equal(va, vb, err_msg=k)


def _wait_for_step(run_dir, proc, step, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        m = run_dir / "manifest.json"
        if m.exists():
            try:
                man = json.loads(m.read_text())
            except ValueError:
                man = {}
            if any(p.get("steps", -1) >= step for p in man.get("phases", {}).values()):
                return man
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"synth ended before step {step}: {err}")
        time.sleep(0.02)
    pytest.fail("no checkpoint in time")
