"""``pwactl synth`` as a user runs it: exit codes, the result file, the printed table."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

import pwactl
from pwactl.cli import main

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "specs" / "double_integrator.toml"


def test_synth_writes_a_loadable_result(tmp_path):
    out = tmp_path / "di.h5"
    r = CliRunner().invoke(main, ["synth", str(SPEC), "-o", str(out), "--max-steps", "3",
                                  "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "step" in r.output and "wrote" in r.output
    ctrl = pwactl.load(out)
    for name, pl in ctrl.layers.items():
        assert len(pl.layers) - 1 <= 3
        assert pl.stop_reason in ("max_steps", "converged", "covers", "max_regions")
    assert (tmp_path / "di.h5.run" / "manifest.json").exists()


def test_synth_bad_input_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 1\n")
    r = CliRunner().invoke(main, ["synth", str(bad), "-o", str(tmp_path / "x.h5")])
    assert r.exit_code == 2
    r = CliRunner().invoke(main, ["resume", str(tmp_path / "nowhere")])
    assert r.exit_code == 2 and "not a pwactl run directory" in r.output
