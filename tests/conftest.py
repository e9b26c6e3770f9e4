"""Shared pytest fixtures (others may append theirs)."""

import pytest
from click.testing import CliRunner


@pytest.fixture
def runner():
    """A click CliRunner; ``runner.invoke(main, [...])`` runs pwactl in-process."""
    return CliRunner()
