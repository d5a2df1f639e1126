"""The patches of the generated C (generator/compile.py): each named, applied by one function,
recorded in the manifest, and a warning when one does not apply."""
from __future__ import annotations

import re
import shutil

import casadi as ca
import numpy as np
import pytest

from fstdyn.generated.manifest import PatchRecord
from fstdyn.generator import emit
from fstdyn.generator.compile import DENSE_KERNEL, CPatch, PatchWarning, apply_patches, compile_library

ABSENT = CPatch(name="absent", replaces="a function CasADi never emits", why="tests the warning",
                pattern=re.compile(r"static int no_such_function\("), rewrite=lambda m: "")


def test_every_expected_patch_applied_on_a_generated_model(one_car_model):
    expected = emit.model_patches(one_car_model.layout.n_wheels)
    assert len(expected) == 2
    assert one_car_model.manifest.deferred.patches == tuple(PatchRecord(p.name, True) for p in expected)
    assert one_car_model.manifest.library.patches == (PatchRecord(DENSE_KERNEL.name, True),)


def test_a_patch_whose_pattern_is_absent_warns_and_leaves_the_source():
    src = "static int casadi_f0(const casadi_real** arg) { return 0; }\n"
    with pytest.warns(PatchWarning, match=r"'absent' not applied: a function CasADi never emits"):
        out, rec = apply_patches(src, (ABSENT,))
    assert out == src and rec == (PatchRecord("absent", False),)


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_the_library_records_applied_and_missed_patches(tmp_path):
    """A real compile: the dense kernel applies to a dense product, the absent patch is recorded
    as not applied, with the warning, and the library still works."""
    A, x = ca.MX.sym("A", 6, 6), ca.MX.sym("x", 6)
    f = ca.Function("f", [A, x], [ca.mtimes(A, x)])
    with pytest.warns(PatchWarning, match="'absent'"):
        rec = compile_library({"f": f}, tmp_path, patches=(DENSE_KERNEL, ABSENT))
    assert rec.error is None and rec.patches == (PatchRecord("dense_kernel", True),
                                                 PatchRecord("absent", False))
    g = ca.external("f", str(tmp_path / rec.library))
    a, v = np.arange(36.0).reshape(6, 6), np.arange(6.0)
    assert np.allclose(np.array(g(a, v)).ravel(), a @ v, rtol=1e-14)


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
@pytest.mark.parametrize("n,m,k", [(37, 11, 3), (16, 5, 1), (3, 7, 2), (1, 20, 3), (1, 61, 4),
                                   (64, 43, 5)])
def test_dense_kernel_is_the_matrix_product(tmp_path, n, m, k):
    """The patched kernel's blocks of 16 and 4 rows and its remainder, and the row-vector case
    (dot products in four accumulators of 16 terms, then the rest); a transposed input too."""
    A, B, C = ca.MX.sym("A", n, m), ca.MX.sym("B", m, k), ca.MX.sym("C", n, k)
    f = ca.Function("f", [A, B, C], [ca.mtimes(A, B), ca.mtimes(A.T, C)])
    rec = compile_library({"f": f}, tmp_path, patches=(DENSE_KERNEL,))
    assert rec.patches == (PatchRecord("dense_kernel", True),)
    g = ca.external("f", str(tmp_path / rec.library))
    rng = np.random.default_rng(n * m * k)
    a, b, c = rng.standard_normal((n, m)), rng.standard_normal((m, k)), rng.standard_normal((n, k))
    ab, atc = g(a, b, c)
    assert np.allclose(np.array(ab), a @ b, rtol=1e-13, atol=1e-13)
    assert np.allclose(np.array(atc), a.T @ c, rtol=1e-13, atol=1e-13)


@pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")
def test_jacobian_sparsity_by_runs_is_casadis_pattern(tmp_path):
    """The library's run-length Jacobian patterns (with_sparsity) expand to the blocks CasADi
    computes, including an empty, a dense and a scattered block; a function not named carries
    none (CasADi then takes its blocks as dense)."""
    x, p = ca.MX.sym("x", 7), ca.MX.sym("p", 5)
    y = ca.vertcat(x[0] * p[4], ca.sin(x[2:6]), x[6] * x[1], ca.sum1(p) * x[3])
    f = ca.Function("f", [x, p, ca.MX.sym("e", 2)], [y, ca.sum1(x) * p], ["x", "p", "e"], ["y", "s"])
    g = ca.Function("g", [x], [2 * x])
    rec = compile_library({"f": f, "g": g}, tmp_path, with_sparsity=("f",), patches=())
    lib = tmp_path / rec.library
    ext = ca.external("f", str(lib))
    for o in range(f.n_out()):
        for i in range(f.n_in()):
            assert ext.jac_sparsity(o, i, False) == f.jac_sparsity(o, i, False), (o, i)
    assert ext.jac_sparsity(0, 2).nnz() == 0 and ext.jac_sparsity(1, 0).is_dense()
    assert ca.external("g", str(lib)).jac_sparsity(0, 0).is_dense()
