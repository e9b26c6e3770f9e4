"""Shared pytest fixtures (others may append theirs)."""

import os

# One OpenBLAS thread, as `pwactl synth` sets it, before anything loads numpy.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402
from click.testing import CliRunner  # noqa: E402


@pytest.fixture
def runner():
    """A click CliRunner; ``runner.invoke(main, [...])`` runs pwactl in-process."""
    return CliRunner()


@pytest.fixture
def live_workers():
    """``live_workers(timeout=5)``: pwactl's local worker processes still alive below
    this process after up to ``timeout`` seconds (a finished pool's exit takes a moment)."""
    return _live_workers


def _live_workers(timeout=5.0):
    import psutil

    def is_live_worker(p):
        try:
            return "popen_loky" in " ".join(p.cmdline()) and p.status() != psutil.STATUS_ZOMBIE
        except psutil.Error:  # gone, or a zombie, meanwhile
            return False

    workers = [p for p in psutil.Process().children(recursive=True) if is_live_worker(p)]
    _, alive = psutil.wait_procs(workers, timeout=timeout)
    return [p for p in alive if is_live_worker(p)]


@pytest.fixture(scope="session")
def build_result():
    """``build_result(spec, steps, out)``: write the result of a bundled spec (a path
    relative to the repository) cut after ``steps`` steps, on one worker, to ``out``."""
    from pathlib import Path

    import pwactl

    root = Path(__file__).resolve().parent.parent

    def build(spec, steps, out):
        pwactl.build(root / spec, out, max_steps=steps, workers=1)
        return out

    return build
