"""Shared pytest fixtures (others may append theirs)."""

import os

# One OpenBLAS thread, as `pwactl synth` sets it, before anything loads numpy: the test
# process is then single-threaded like the command, and its local workers run from a
# forkserver forked from it (pwactl.reach.forked_forkserver), the command's path.  Tests of
# multiprocessing's own forkserver start a thread in a process of their own.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402
from click.testing import CliRunner  # noqa: E402


@pytest.fixture
def runner():
    """A click CliRunner; ``runner.invoke(main, [...])`` runs pwactl in-process."""
    return CliRunner()
