"""Result file: write -> read round trip, atomic writing, refusal of bad files.

Also holds the hand-built results other store/law tests import
(``double_integrator_result``), made without the reach package's synthesis:
layer j is the one-step pre-set of layer j-1 under the single mode.
"""

from pathlib import Path

import h5py
import numpy as np
import pytest

import pwactl
from pwactl.errors import ResultFileError
from pwactl.geometry.operations import intersect, minimal
from pwactl.geometry.polytope import Polytope, PolytopeStack
from pwactl.law.table import PiecewiseAffineLaw
from pwactl.reach.preset import pre_set
from pwactl.results import PhaseLayers, Piece, StepRow, SynthesisResult
from pwactl.store import SCHEMA_VERSION, read_result, write_checks, write_result

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"


def hand_layers(problem, phase_name, steps):
    """PhaseLayers by repeated pre-sets of the target under mode 0 (one piece per layer)."""
    phase = problem.phase(phase_name)
    target = minimal(intersect(phase.target, phase.X))
    layers = [(Piece(target, 0, -1, -1),)]
    rows = []
    for j in range(1, steps + 1):
        P = pre_set(problem, phase, 0, layers[-1][0])
        layers.append((Piece(P, j, 0, 0),))
        rows.append(StepRow(step=j, generated=1, pruned=0, merged=0, pieces=1, total_pieces=j,
                            volume_fraction=0.1 * j, volume_method="mc:1000:seed=0", lps=10 * j,
                            seconds=0.01 * j))
    return PhaseLayers(phase=phase_name, layers=tuple(layers), diagnostics=tuple(rows),
                       stop_reason="max_steps", handover=None)


def pieces_law(problem, pl, seed=0):
    """A law whose regions are the layer pieces themselves, with random F, G (store tests only)."""
    rng = np.random.default_rng(seed)
    pieces = [p for layer in pl.layers[1:] for p in layer]
    R, n, m = len(pieces), problem.n, problem.m
    return PiecewiseAffineLaw(
        phase=pl.phase, regions=PolytopeStack.from_list([p.polytope for p in pieces], dim=n),
        F=rng.normal(size=(R, m, n)), G=rng.normal(size=(R, m)),
        layer=np.array([p.layer for p in pieces], dtype=np.int64),
        mode=np.array([p.mode for p in pieces], dtype=np.int64),
        piece=np.zeros(R, dtype=np.int64),
        successor=np.array([p.successor for p in pieces], dtype=np.int64))


def double_integrator_result(steps=4):
    problem = pwactl.load_spec(SPECS / "double_integrator.toml")
    pl = hand_layers(problem, "regulate", steps)
    return SynthesisResult(problem=problem, phases=(pl,))


def assert_polytope_equal(P, Q):
    assert P.A.shape == Q.A.shape
    np.testing.assert_array_equal(P.A, Q.A)
    np.testing.assert_array_equal(P.b, Q.b)


def assert_optional_array_equal(a, b):
    assert (a is None) == (b is None)
    if a is not None:
        np.testing.assert_array_equal(a, b)


def assert_problem_equal(p, q):
    for key in ("name", "states", "inputs", "units", "Ts", "parameters", "spec_text", "spec_hash",
                "source", "discretization", "description"):
        assert getattr(p, key) == getattr(q, key), key
    assert len(p.modes) == len(q.modes)
    for a, b in zip(p.modes, q.modes):
        assert a.name == b.name
        for key in ("A", "B", "f", "Ac", "Bc", "fc"):
            assert_optional_array_equal(getattr(a, key), getattr(b, key))
        assert_polytope_equal(a.domain, b.domain)
    assert [ph.name for ph in p.phases] == [ph.name for ph in q.phases]
    for a, b in zip(p.phases, q.phases):
        assert a.modes == b.modes and a.hands_over_to == b.hands_over_to
        assert a.synthesis == b.synthesis
        for key in ("constraints", "X", "U", "target"):
            assert_polytope_equal(getattr(a, key), getattr(b, key))
        for key in ("Q", "R", "P", "x_ref", "u_ref"):
            np.testing.assert_array_equal(getattr(a.cost, key), getattr(b.cost, key))
        sa, sb = a.stop, b.stop
        for key in ("max_steps", "max_regions", "time_limit", "until_converged"):
            assert getattr(sa, key) == getattr(sb, key), key
        assert (sa.until_covers is None) == (sb.until_covers is None)
        if sa.until_covers is not None:
            assert sa.until_covers.phase == sb.until_covers.phase
            assert_optional_array_equal(sa.until_covers.points, sb.until_covers.points)
            assert (sa.until_covers.box is None) == (sb.until_covers.box is None)
            if sa.until_covers.box is not None:
                assert_polytope_equal(sa.until_covers.box, sb.until_covers.box)
    assert (p.simulation is None) == (q.simulation is None)
    if p.simulation is not None:
        s, t = p.simulation, q.simulation
        for key in ("x0", "lq_Q", "lq_R", "u0"):
            assert_optional_array_equal(getattr(s, key), getattr(t, key))
        for key in ("t_end", "setpoints", "lq_Qi", "options", "initial_condition", "initial_mode",
                    "lq_mode"):
            assert getattr(s, key) == getattr(t, key), key


def assert_law_equal(a, b):
    assert a.phase == b.phase
    for key in ("rows", "b", "offsets"):
        np.testing.assert_array_equal(getattr(a.regions, key), getattr(b.regions, key))
    for key in ("F", "G", "layer", "mode", "piece", "successor"):
        x, y = getattr(a, key), getattr(b, key)
        assert x.dtype == y.dtype and x.shape == y.shape, key
        np.testing.assert_array_equal(x, y)


@pytest.fixture(scope="module")
def di_file(tmp_path_factory):
    res = double_integrator_result()
    laws = {"regulate": pieces_law(res.problem, res.phases[0])}
    path = tmp_path_factory.mktemp("store") / "di.h5"
    write_result(path, res, laws, checks={"coverage": {"passed": True, "samples": 100}})
    return path, res, laws


def test_round_trip_identical(di_file):
    path, res, laws = di_file
    back = read_result(path)
    assert_problem_equal(res.problem, back.problem)
    assert_law_equal(laws["regulate"], back.laws["regulate"])
    pl, ql = res.phases[0], back.layers["regulate"]
    assert ql.stop_reason == pl.stop_reason and ql.handover == pl.handover
    assert ql.diagnostics == pl.diagnostics
    assert len(ql.layers) == len(pl.layers)
    for la, lb in zip(pl.layers, ql.layers):
        assert len(la) == len(lb)
        for a, b in zip(la, lb):
            assert (a.layer, a.mode, a.successor) == (b.layer, b.mode, b.successor)
            assert_polytope_equal(a.polytope, b.polytope)
    assert back.checks == {"coverage": {"passed": True, "samples": 100}}
    assert back.attrs["schema_version"] == SCHEMA_VERSION
    assert back.attrs["spec_hash"] == res.problem.spec_hash


def test_law_geometry_stored(di_file):
    path, _, laws = di_file
    geo = read_result(path).law_geometry["regulate"]
    law = laws["regulate"]
    for r, P in enumerate(law.regions):
        c, rad = geo["chebyshev_centre"][r], geo["chebyshev_radius"][r]
        assert rad > 0 and np.all(P.A @ c + rad <= P.b + 1e-7)
        # box corners from an independent estimate: random points of P stay inside the box
        pts = np.random.default_rng(r).uniform(-6, 6, (20000, 2))
        inside = pts[P.contains_points(pts)]
        assert np.all(inside >= geo["bbox_lo"][r] - 1e-9) and np.all(inside <= geo["bbox_hi"][r] + 1e-9)
        assert np.allclose(inside.min(axis=0), geo["bbox_lo"][r], atol=0.2)


def test_plain_h5py_layout(di_file):
    path, res, laws = di_file
    with h5py.File(path, "r") as h:
        assert h.attrs["format"] == b"pwactl-result"
        assert h.attrs["schema_version"] == SCHEMA_VERSION.encode()
        for key in ("pwactl_version", "spec_hash", "created"):
            assert key in h.attrs
        g = h["phases/000/law"]
        R = len(laws["regulate"])
        assert g["F"].shape == (R, 1, 2) and g["F"].dtype == np.float64
        assert g["offsets"].dtype == np.int64 and g["offsets"].shape == (R + 1,)
        assert h["phases/000/diagnostics"].dtype.names[0] == "step"
        assert h["model/modes/000/A"].shape == (2, 2)
        assert h["spec/text"][()].decode() == res.problem.spec_text

        def no_vlen(name, obj):
            if isinstance(obj, h5py.Dataset):
                assert h5py.check_string_dtype(obj.dtype) is None or \
                    h5py.check_string_dtype(obj.dtype).length is not None, name
        h.visititems(no_vlen)


def test_powertrain_problem_round_trip(tmp_path):
    problem = pwactl.load_spec(SPECS / "powertrain.toml")
    res = SynthesisResult(problem=problem, phases=())
    path = write_result(tmp_path / "pt.h5", res, {})
    back = read_result(path)
    assert_problem_equal(problem, back.problem)
    assert back.laws == {} and back.checks is None
    assert back.problem.phase("contact").synthesis.margin == 5e-6  # not the default
    assert back.problem.phase("contact").synthesis.max_rows == 24


def test_handover_round_trip(tmp_path):
    res = double_integrator_result(steps=2)
    pl = res.phases[0]
    ho = {"next": "other", "holds": False, "witness": [0.5, -0.25]}
    pl2 = PhaseLayers(pl.phase, pl.layers, pl.diagnostics, "converged", ho)
    path = write_result(tmp_path / "ho.h5", SynthesisResult(res.problem, (pl2,)), {})
    back = read_result(path)
    assert back.layers["regulate"].handover == ho
    assert "regulate" not in back.laws


def test_write_checks_replaces_atomically(di_file, tmp_path):
    path, _, _ = di_file
    copy = tmp_path / "copy.h5"
    copy.write_bytes(path.read_bytes())
    write_checks(copy, {"decrease": {"passed": False, "witness": np.array([1.0, 2.0])}})
    assert read_result(copy).checks == {"decrease": {"passed": False, "witness": [1.0, 2.0]}}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.h5"]


def test_writer_leaves_no_temporary_on_failure(tmp_path):
    res = double_integrator_result(steps=1)
    with pytest.raises(TypeError):
        write_result(tmp_path / "x.h5", res, {}, checks={"bad": object()})
    assert list(tmp_path.iterdir()) == []


# -- refusal ---------------------------------------------------------------------------------
def test_truncated_file_refused(di_file, tmp_path):
    path, _, _ = di_file
    data = path.read_bytes()
    bad = tmp_path / "trunc.h5"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ResultFileError, match="truncated"):
        pwactl.load(bad)


def test_foreign_files_refused(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(ResultFileError, match="not an HDF5 file"):
        pwactl.load(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h:
        h["x"] = np.arange(3)
    with pytest.raises(ResultFileError, match="not a pwactl result"):
        pwactl.load(other)
    with pytest.raises(ResultFileError, match="no such"):
        pwactl.load(tmp_path / "missing.h5")


def test_unknown_major_schema_refused(di_file, tmp_path):
    path, _, _ = di_file
    for version, ok in (("3.0", False), ("0.9", False), ("1.7", True), ("2.4", True), ("x", False)):
        copy = tmp_path / f"v{version}.h5"
        copy.write_bytes(path.read_bytes())
        with h5py.File(copy, "r+") as h:
            h.attrs["schema_version"] = np.bytes_(version.encode())
        if ok:
            assert len(pwactl.load(copy).laws["regulate"]) == 4
        else:
            with pytest.raises(ResultFileError, match="schema"):
                pwactl.load(copy)


def test_damaged_content_refused(di_file, tmp_path):
    path, _, _ = di_file
    copy = tmp_path / "damaged.h5"
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "r+") as h:
        del h["phases/000/law/F"]
    with pytest.raises(ResultFileError, match="damaged"):
        pwactl.load(copy)


def _flip_first_byte(path, dataset):
    """Flip the first stored byte of ``dataset`` in the file, behind h5py's back."""
    with h5py.File(path, "r") as h:
        ds = h[dataset]
        offset = ds.id.get_chunk_info(0).byte_offset if ds.chunks else ds.id.get_offset()
    data = bytearray(path.read_bytes())
    data[offset] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("dataset", ["phases/000/layers/mode", "phases/000/law/G",
                                     "phases/000/law/layer", "phases/000/diagnostics",
                                     "model/states", "model/phases/000/modes"])
def test_a_flipped_byte_in_a_small_dataset_is_refused(di_file, tmp_path, dataset):
    """Every non-empty array carries a checksum, the small ones too (a flipped byte in
    layers/mode once passed every command, verify included)."""
    path, _, _ = di_file
    copy = tmp_path / "flipped.h5"
    copy.write_bytes(path.read_bytes())
    _flip_first_byte(copy, dataset)
    with pytest.raises(ResultFileError, match="damaged"):
        pwactl.load(copy)


@pytest.mark.parametrize("edit", ["nan gain", "short gain", "spec text"])
def test_an_inconsistent_law_or_spec_text_is_refused(di_file, tmp_path, edit):
    path, _, _ = di_file
    copy = tmp_path / "edited.h5"
    copy.write_bytes(path.read_bytes())
    with h5py.File(copy, "r+") as h:
        law = h["phases/000/law"]
        if edit == "nan gain":
            F = law["F"][()]
            F[0] = np.nan
            del law["F"]
            law["F"] = F
        elif edit == "short gain":
            F = law["F"][()]
            del law["F"]
            law["F"] = F[:1]
        else:
            text = h["spec/text"][()]
            del h["spec/text"]
            h["spec/text"] = text.replace(b"=", b"= ", 1)
    with pytest.raises(ResultFileError, match="damaged"):
        pwactl.load(copy)
