"""Both powertrain phases on local processes: the same layers as in-process, and a signal
in the middle of the second phase checkpoints its partial step; the resume equals."""

from __future__ import annotations

import io
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from pwactl import load_spec
from pwactl.errors import Interrupted
from pwactl.reach import resume, synthesize
from pwactl.results import StepRow
from pwactl.reach.progress import Progress

from problems import layers_signature as _flat

ROOT = Path(__file__).resolve().parent.parent
POWERTRAIN = ROOT / "specs" / "powertrain.toml"
STEPS = 13  # both phases still have single-piece layers up to here: a couple of seconds


@pytest.fixture(scope="module")
def problem():
    return load_spec(POWERTRAIN)


@pytest.fixture(scope="module")
def serial(problem):
    return synthesize(problem, max_steps=STEPS, workers=1)


def test_two_processes_equal_in_process(problem, serial):
    assert [ph.phase for ph in serial.phases] == ["approach", "contact"]
    par = synthesize(problem, max_steps=STEPS, workers=2)
    assert _flat(par) == _flat(serial)
    assert [ph.stop_reason for ph in par.phases] == ["max_steps", "max_steps"]


def test_handover_not_reached_names_a_point_outside_every_piece(problem, serial):
    """After 13 steps the approach target is not yet inside K_13(contact): the hand-over
    (answered by contact's last until_covers test) says so, and its witness is a point of
    the target that no piece of contact contains."""
    ho = serial.phases[0].handover
    assert ho["next"] == "contact" and ho["holds"] is False
    w = np.asarray(ho["witness"], dtype=float)[None, :]
    assert problem.phase("approach").target.contains_points(w)[0]
    contact = serial.phases[1]
    assert not any(p.polytope.contains_points(w)[0] for L in contact.layers for p in L)


class _SigtermInSecondPhase(Progress):
    """Sends SIGTERM to this process once the second phase has finished a few steps."""

    def __init__(self):
        super().__init__(enabled=False)
        self.steps = {}
        self.sent = False

    def step_done(self, name, row):
        self.steps[name] = row.step
        if not self.sent and len(self.steps) == 2 and min(self.steps.values()) >= 3:
            self.sent = True
            os.kill(os.getpid(), signal.SIGTERM)


def test_sigterm_in_the_second_phase_then_resume(problem, serial, tmp_path):
    run_dir = tmp_path / "run"
    prog = _SigtermInSecondPhase()
    with pytest.raises(Interrupted, match="pwactl resume"):
        synthesize(problem, max_steps=STEPS, workers=2, run_dir=run_dir, checkpoint_every=0,
                   progress=prog)
    assert prog.sent
    man = json.loads((run_dir / "manifest.json").read_text())
    assert not man["finished"]
    steps = {name: info["steps"] for name, info in man["phases"].items()}
    assert max(steps.values()) == STEPS and 3 <= min(steps.values()) < STEPS, steps
    # one partial-step entry per phase that had finished batches of its running step
    partial = man["partial"] or []
    assert isinstance(partial, list)
    assert len({p["phase"] for p in partial}) == len(partial)
    for p in partial:
        assert p["step"] == steps[p["phase"]] + 1
        assert (run_dir / p["file"]).is_file() and p["file"] in man["files"]
    result, manifest = resume(run_dir, workers=2)
    assert manifest["finished"] and manifest["partial"] is None
    assert _flat(result) == _flat(serial)


def test_progress_bars_of_phases_running_together():
    buf = io.StringIO()
    prog = Progress(True, stream=buf, tty=True)
    row = StepRow(step=1, generated=1, pruned=0, merged=0, pieces=1, total_pieces=1,
                  volume_fraction=0.25, volume_method="mc", lps=3, seconds=0.1)
    prog.phase_start("contact", 0, 5)
    prog.phase_start("approach", 0, 4)
    prog.step_done("approach", row)
    prog.step_done("contact", row)
    prog.phase_end("contact", "covers")
    prog.phase_start("third", 0, 2)  # takes the line contact's bar freed
    prog.phase_end("approach", "covers")
    prog.phase_end("third", "max_steps")
    text = buf.getvalue()
    for name in ("contact", "approach", "third"):
        assert f"phase {name}:" in text
    assert text.count("stopped (covers)") == 2 and "stopped (max_steps)" in text
    assert "1/4" in text and "1/5" in text


def test_every_manifest_names_only_written_layers(problem, serial, tmp_path, monkeypatch):
    """A completed step's checkpoint is written after the next round is queued:
    still, at every manifest write, each layer the manifest counts is on disk and every
    diagnostics row has its volume (a kill -9 between any two writes leaves a valid run)."""
    from pwactl.reach.checkpoint import RunDirectory

    seen = []
    original = RunDirectory.write_manifest

    names = [ph.name for ph in problem.phases]

    def checked(self):
        for name, info in self.manifest["phases"].items():
            k = names.index(name)
            for j in range(info["steps"] + 1):
                assert (self.path / f"p{k}_layer{j:05d}.npz").is_file(), (name, j)
            assert len(info["diagnostics"]) == max(info["steps"], 0)
            assert all(np.isfinite(r["volume_fraction"]) for r in info["diagnostics"])
        seen.append(sum(max(i["steps"], 0) for i in self.manifest["phases"].values()))
        original(self)

    monkeypatch.setattr(RunDirectory, "write_manifest", checked)
    res = synthesize(problem, max_steps=STEPS, workers=2, run_dir=tmp_path / "run")
    assert seen[-1] == 2 * STEPS and sorted(seen) == seen  # every step was checkpointed
    assert _flat(res) == _flat(serial)
    np.testing.assert_array_equal([r.volume_fraction for ph in res.phases for r in ph.diagnostics],
                                  [r.volume_fraction for ph in serial.phases for r in ph.diagnostics])
