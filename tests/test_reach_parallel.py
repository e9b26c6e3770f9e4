"""Same layers serial, on local processes and on a dask cluster."""

from __future__ import annotations

import numpy as np
import pytest

from pwactl.model import StopRules
from pwactl.reach import synthesize

from test_reach_layers import sincos


def _flat(result, with_lps=True):
    out = []
    for ph in result.phases:
        out.append((ph.phase, ph.stop_reason))
        for L in ph.layers:
            for p in L:
                out.append((p.layer, p.mode, p.successor, p.polytope.A.tobytes(),
                            p.polytope.b.tobytes()))
        for r in ph.diagnostics:
            out.append((r.step, r.generated, r.pruned, r.merged, r.pieces, r.total_regions,
                        r.volume_fraction) + ((r.lps,) if with_lps else ()))
    return out


@pytest.fixture(scope="module")
def serial():
    return synthesize(sincos(StopRules(max_steps=5)), workers=1)


def test_two_processes_equal_serial(serial):
    par = synthesize(sincos(StopRules(max_steps=5)), workers=2)
    assert _flat(par) == _flat(serial)


def test_dask_local_cluster_equals_serial(serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        res = synthesize(sincos(StopRules(max_steps=5)), scheduler=cluster.scheduler_address)
    # LP counts are per process; two dask workers in one process share the counter
    assert _flat(res, with_lps=False) == _flat(serial, with_lps=False)
    assert sum(r.lps for r in res.phases[0].diagnostics) > 0
