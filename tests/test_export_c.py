"""Exported C code: compiles warning-free, and equals the Python controller on 10^4 states.

The C library is built with the system compiler (gcc, else cc) as a shared
library and called through ctypes.  References: ``ctrl.evaluate`` (exported with
the result's problem: the same scaled frame, admissible inputs and target, so
they agree at every state) and a sequential first-hit search written here.
States within 1e-6 of any region boundary (|margin| < 1e-6 for some region)
are left out of the identity check against the law's own rows (in the user's
units): there the answer legitimately depends on rounding and on the frame
(the exported rows are the pooled ones, unit-norm in the frame).  The Python
tree and the C tree agree everywhere.
"""

import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import pwactl
from pwactl.cli import main
from pwactl.errors import PwactlError
from pwactl.export import export_c
from pwactl.export.c_build import CController, build_shared_library, find_c_compiler
from pwactl.export.c_code import prepare_phase
from pwactl.export.float32 import float32_row_bound, float32_u_bound
from pwactl.export.synthetic import grid_law, triangulated_law
from pwactl.geometry.tolerances import CONTAIN_TOL
from pwactl.law.region_law import explicit_law
from pwactl.store import write_result

from test_store import double_integrator_result

COMPILER = find_c_compiler()
needs_cc = pytest.mark.skipif(COMPILER is None, reason="no C compiler (gcc or cc) on PATH")
N_STATES = 10_000


def margins(law, X):
    """max_k (A_r x - b_r)_k for every state and region, from the law's own rows."""
    out = np.empty((X.shape[0], len(law)))
    for r in range(len(law)):
        P = law.regions[r]
        out[:, r] = (X @ P.A.T - P.b).max(axis=1)
    return out


def first_hit_u(law, X, M):
    inside = M <= CONTAIN_TOL
    region = np.where(inside.any(axis=1), inside.argmax(axis=1), -1)
    u = np.full((X.shape[0], law.G.shape[1]), np.nan)
    ok = region >= 0
    u[ok] = np.einsum("kij,kj->ki", law.F[region[ok]], X[ok]) + law.G[region[ok]]
    return region, u


def build(tmp_path, laws, **kw):
    out = export_c(laws, tmp_path / "c", **{"problem": None, **kw})
    stderr = build_shared_library([out.source], tmp_path / "libctl.so",
                                  extra_flags=("-Werror", "-I", str(out.header.parent)))
    assert stderr.strip() == ""
    return out


@pytest.fixture(scope="module")
def di_file(tmp_path_factory):
    res = double_integrator_result(steps=6)
    law = explicit_law(res.problem, res.phases[0])
    path = tmp_path_factory.mktemp("export") / "di.h5"
    write_result(path, res, {"regulate": law})
    return path


def compare(law, lib, X, tree, u_tol, row_slack=0.0):
    M = margins(law, X)
    ref_region, ref_u = first_hit_u(law, X, M)
    clear = np.abs(M - CONTAIN_TOL).min(axis=1) > 1e-6 + row_slack
    assert clear.mean() > 0.98
    for kind in ("tree", "sequential"):
        U, region = lib.evaluate(X, kind)
        assert np.array_equal(region[clear], ref_region[clear]), kind
        hit = clear & (region >= 0)
        err = np.abs(U[hit] - ref_u[hit])
        assert np.all(err <= u_tol(X[hit], region[hit])), kind
        assert np.all(np.isnan(U[region < 0]))  # u untouched on -1
    return ref_region


@needs_cc
def test_double_equals_python_and_ctrl_evaluate(di_file, tmp_path):
    ctrl = pwactl.load(di_file)
    law = ctrl.laws["regulate"]
    out = build(tmp_path, ctrl.laws, spec_hash=ctrl.attrs["spec_hash"], problem=ctrl.problem)
    text = out.source.read_text()
    assert ctrl.attrs["spec_hash"] in text and "static const double" in text
    lib = CController(tmp_path / "libctl.so", 2, 1)
    rng = np.random.default_rng(0)
    X = rng.uniform(-6, 6, (N_STATES, 2))
    tree = prepare_phase("regulate", law, problem=ctrl.problem).tree
    ref = compare(law, lib, X, tree, lambda X, r: 1e-9)
    assert 0.1 < (ref >= 0).mean() < 0.95
    # and against ctrl.evaluate, the library's own evaluation
    ev = ctrl.evaluate(X, phase="regulate")
    U, region = lib.evaluate(X, "tree")
    assert np.array_equal(region, ev.region)        # same frame, same tables: everywhere
    hit = region >= 0
    assert np.max(np.abs(U[hit] - ev.u[hit])) <= 1e-12
    assert np.array_equal(lib.state_layer(X, region), ev.layer)
    assert [lib.layer(int(r)) for r in region[hit][:50]] == list(law.layer[region[hit][:50]])
    assert lib.layer(-1) == -1
    # and the Python tree agrees with the C tree everywhere (same tables, same tests)
    assert np.array_equal(tree.locate(X), region)


@needs_cc
def test_float32_within_documented_bound(tmp_path):
    rng = np.random.default_rng(3)
    law = triangulated_law(n=3, cells=2, m=2, rng=rng, lo=[-200, -5, 0], hi=[400, 5, 30])
    out = build(tmp_path, {"p": law}, float32=True)
    assert "static const float" in out.source.read_text()
    lib = CController(tmp_path / "libctl.so", 3, 2)
    X = rng.uniform([-220, -6, -2], [420, 6, 32], (N_STATES, 3))
    tree = prepare_phase("p", law, float32=True).tree
    slack = float(float32_row_bound(X, np.abs(law.regions.b).max()).max())
    assert slack < 1e-4  # the bound is meaningful at this scale
    compare(law, lib, X, tree, lambda Xh, r: float32_u_bound(law, Xh, r), row_slack=slack)
    # u really is single-precision: the error is above double round-off somewhere
    U, region = lib.evaluate(X)
    ref_region, ref_u = first_hit_u(law, X, margins(law, X))
    same = (region == ref_region) & (region >= 0)
    assert np.max(np.abs(U[same] - ref_u[same])) > 1e-9


@needs_cc
def test_nan_and_outside(tmp_path):
    law = grid_law([0, 0], [1, 1], 3, rng=np.random.default_rng(0))
    build(tmp_path, {"g": law})
    lib = CController(tmp_path / "libctl.so", 2, 1)
    X = np.array([[np.nan, 0.5], [0.5, np.nan], [2.0, 0.5], [0.5, 0.5]])
    for kind in ("tree", "sequential"):
        U, region = lib.evaluate(X, kind, fill=7.0)
        assert list(region[:3]) == [-1, -1, -1] and region[3] >= 0
        assert np.all(U[:3] == 7.0)


@needs_cc
def test_several_phases_get_suffixed_functions(tmp_path):
    rng = np.random.default_rng(1)
    laws = {"approach": grid_law([0, 0], [1, 1], 3, rng=rng, phase="approach"),
            "contact-2": grid_law([0, 0], [2, 2], 2, rng=rng, phase="contact-2")}
    out = build(tmp_path, laws)
    header = out.header.read_text()
    assert "pwactl_eval_approach(" in header and "pwactl_eval_contact_2_sequential(" in header
    assert "pwactl_eval(" not in header
    X = rng.uniform(0, 2, (200, 2))
    for name, suffix in (("approach", "_approach"), ("contact-2", "_contact_2")):
        lib = CController(tmp_path / "libctl.so", 2, 1, suffix=suffix)
        _, region = lib.evaluate(X)
        law = laws[name]
        ref, _ = first_hit_u(law, X, margins(law, X))
        clear = np.abs(margins(law, X) - CONTAIN_TOL).min(axis=1) > 1e-6
        assert np.array_equal(region[clear], ref[clear])


@needs_cc
def test_header_compiles_alone_and_from_cplusplus_style_driver(tmp_path):
    law = grid_law([0, 0], [1, 1], 2, rng=np.random.default_rng(0))
    out = export_c({"g": law}, tmp_path / "c", problem=None)
    driver = tmp_path / "main.c"
    driver.write_text('#include <stdio.h>\n#include "pwactl_controller.h"\n'
                      'int main(void) { double x[PWACTL_N] = {0.3, 0.6}; double u[PWACTL_M];\n'
                      '  int r = pwactl_eval(x, u); int s = pwactl_eval_sequential(x, u);\n'
                      '  printf("%d %d\\n", r, s); return r == s ? 0 : 1; }\n')
    exe = tmp_path / "drv"
    proc = subprocess.run([COMPILER, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror",
                           "-I", str(out.header.parent), str(driver), str(out.source), "-o",
                           str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True)
    assert run.returncode == 0 and int(run.stdout.split()[0]) >= 0


def test_cli_export(di_file, tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["export", str(di_file), "--c", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    assert "regulate: pwactl_eval:" in res.output
    header = (tmp_path / "out" / "pwactl_controller.h").read_text()
    assert "spec hash: " in header and "#define PWACTL_N 2" in header
    res = runner.invoke(main, ["export", str(di_file), "--c", str(tmp_path / "o2"), "--phase",
                               "regulate", "--float32"])
    assert res.exit_code == 0, res.output
    assert "static const float" in (tmp_path / "o2" / "pwactl_controller.c").read_text()


@pytest.mark.parametrize("args,message", [
    (["--phase", "nope"], "unknown phase 'nope'"),
])
def test_cli_export_bad_phase(di_file, tmp_path, args, message):
    res = CliRunner().invoke(main, ["export", str(di_file), "--c", str(tmp_path / "o"), *args])
    assert res.exit_code == 2
    assert message in res.output


def test_cli_export_bad_file(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    res = CliRunner().invoke(main, ["export", str(bad), "--c", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "bad.h5" in res.output


@needs_cc
@pytest.mark.parametrize("width", [8, 64])
def test_narrow_masks_equal_the_python_tree(tmp_path, width, monkeypatch):
    """The C's mask walk (set bits, then every row from the last bit on) tests what the
    Python tree tests: the same regions at every state, with regions of up to 90 rows."""
    import pwactl.locate.build as tree_build
    from test_search_tree import first_hit, many_row_law

    monkeypatch.setattr(tree_build, "MASK_WIDTHS", (width,))
    law = many_row_law(np.random.default_rng(1))
    build(tmp_path, {"synthetic": law}, leaf_rows=24)
    lib = CController(tmp_path / "libctl.so", 2, 1)
    X = np.random.default_rng(2).uniform(-3.5, 3.5, (N_STATES, 2))
    tree = prepare_phase("synthetic", law, leaf_rows=24).tree
    assert tree.mask_bits == width
    _, region = lib.evaluate(X, "tree")
    assert np.array_equal(region, tree.locate(X))
    M = margins(law, X)
    clear = np.abs(M - CONTAIN_TOL).min(axis=1) > 1e-6
    assert np.array_equal(region[clear], first_hit(law, X)[clear])


@needs_cc
@pytest.mark.parametrize("paired", [False, True])
def test_entry_pairs_equal_the_python_tree(tmp_path, paired, monkeypatch):
    """Leaf entries written as they are or as indices into distinct (region, mask) pairs
    (built here with numpy's unique, not the exporter's code): the C answers as the
    Python tree."""
    import pwactl.export.c_code as c_code
    from test_search_tree import many_row_law

    def pairs(region, mask, mask_bytes):
        if not paired:
            return region, mask, None
        key, first, inv = np.unique(np.column_stack([region, mask.astype(np.int64)]), axis=0,
                                    return_index=True, return_inverse=True)
        return region[first], mask[first], inv.reshape(-1)

    monkeypatch.setattr(c_code, "_entry_tables", pairs)
    law = many_row_law(np.random.default_rng(3))
    out = build(tmp_path, {"synthetic": law}, leaf_rows=24)
    assert ("_ent_pair" in out.source.read_text()) == paired
    lib = CController(tmp_path / "libctl.so", 2, 1)
    X = np.random.default_rng(4).uniform(-3.5, 3.5, (N_STATES, 2))
    _, region = lib.evaluate(X, "tree")
    assert np.array_equal(region, prepare_phase("synthetic", law, leaf_rows=24).tree.locate(X))


@needs_cc
@pytest.mark.parametrize("names", [("pwactl",), ("a", "a_grp"), ("a", "a_node", "pwactl_in")])
def test_phase_names_that_spell_other_c_names_still_compile(tmp_path, names):
    """Phase "pwactl" made a table pwactl_layer beside the function pwactl_layer, and
    phases "a", "a_grp" two tables a_grp_box: gcc refused the file that export wrote."""
    rng = np.random.default_rng(2)
    laws = {name: grid_law([0, 0], [1, 1], 2, rng=rng, phase=name) for name in names}
    out = build(tmp_path, laws)
    X = rng.uniform(0, 1, (100, 2))
    for name in names:
        lib = CController(tmp_path / "libctl.so", 2, 1, suffix="_" + name if len(names) > 1 else "")
        _, region = lib.evaluate(X)
        law = laws[name]
        ref, _ = first_hit_u(law, X, margins(law, X))
        clear = np.abs(margins(law, X) - CONTAIN_TOL).min(axis=1) > 1e-6
        assert np.array_equal(region[clear], ref[clear])
    assert "pwactl_eval" in out.header.read_text()


def test_phase_names_with_one_c_name_are_refused(tmp_path):
    rng = np.random.default_rng(3)
    laws = {name: grid_law([0, 0], [1, 1], 2, rng=rng, phase=name) for name in ("go-1", "go_1")}
    with pytest.raises(PwactlError, match="phases 'go-1', 'go_1' give the same C name"):
        export_c(laws, tmp_path / "c", problem=None)
    assert not (tmp_path / "c" / "pwactl_controller.h").exists()


def test_export_replaces_both_files_or_neither(di_file, tmp_path):
    """A failure writing the .c left the new header beside the old source."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "pwactl_controller.h").write_text("old header")
    (out / "pwactl_controller.c").mkdir()  # the source cannot be written
    res = CliRunner().invoke(main, ["export", str(di_file), "--c", str(out)])
    assert res.exit_code == 2 and "is a directory" in res.output
    assert (out / "pwactl_controller.h").read_text() == "old header"
    assert sorted(p.name for p in out.iterdir()) == ["pwactl_controller.c", "pwactl_controller.h"]
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    res = CliRunner().invoke(main, ["export", str(di_file), "--c", str(blocker / "sub")])
    assert res.exit_code == 2 and "--c" in res.output and "Traceback" not in res.output


@needs_cc
def test_float32_header_bound_counts_the_moved_gains(tmp_path):
    """An independent test found the float C's u up to 92 times the header's bound away from
    the double law's: the bound left out the gains that export moved back inside a mixed
    input row after rounding.  The header now states that move, and the bound holds."""
    import re

    spec = Path(__file__).resolve().parent / "specs" / "float32_two_inputs.toml"
    h5 = tmp_path / "two.h5"
    r = CliRunner().invoke(main, ["synth", str(spec), "-o", str(h5), "--workers", "1"])
    assert r.exit_code == 0, r.output
    ctrl = pwactl.load(h5)
    out = export_c(ctrl.laws, tmp_path / "c", float32=True, problem=ctrl.problem)
    stderr = build_shared_library([out.source], tmp_path / "libctl.so",
                                  extra_flags=("-Werror", "-I", str(out.header.parent)))
    assert stderr.strip() == ""
    moved = re.search(r"\|dG_i\| <= ([^:]+):", out.header.read_text())
    assert moved is not None
    dG = np.array([float(v) for v in moved.group(1).split(",")])
    lib = CController(tmp_path / "libctl.so", 2, 2)
    rng = np.random.default_rng(0)
    X = rng.uniform([-3, -0.002], [3, 0.002], (20000, 2))
    U, region = lib.evaluate(X)
    ref = ctrl.evaluate(X)
    same = np.flatnonzero((region == ref.region) & (region >= 0))
    assert same.size > 1000
    law = ctrl.laws["s"]
    F, G = law.F[region[same]], law.G[region[same]]
    bound = (2.0 ** -24 + 4 * 2.0 ** -53) * (np.einsum("kij,kj->ki", np.abs(F), np.abs(X[same]))
                                           + np.abs(G)) + dG
    assert np.all(np.abs(U[same] - ref.u[same]) <= bound * (1 + 1e-9))


def test_the_library_export_of_a_controller_is_the_cli_export(di_file, tmp_path):
    """`pwactl.export(ctrl.laws, DIR)` without problem= wrote a C whose inputs left U (up to
    3.9 with |u| <= 1) and which never saw a target (an independent test): a dict of laws
    now needs problem=, and a Controller exports as the CLI does."""
    ctrl = pwactl.load(di_file)
    with pytest.raises(TypeError, match="problem=ctrl.problem"):
        pwactl.export(ctrl.laws, tmp_path / "bare")
    lib_out = pwactl.export(ctrl, tmp_path / "lib")
    res = CliRunner().invoke(main, ["export", str(di_file), "--c", str(tmp_path / "cli")])
    assert res.exit_code == 0, res.output
    for suffix in (".h", ".c"):
        lib_text = (tmp_path / "lib" / f"pwactl_controller{suffix}").read_text()
        cli_text = (tmp_path / "cli" / f"pwactl_controller{suffix}").read_text()
        assert lib_text.replace(pwactl.__version__, "") == cli_text.replace(pwactl.__version__, "")
