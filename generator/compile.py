"""Compile emitted functions to C with gcc: the fast path of the runtime.

CasADi's generated C is used as it is, except for a few named patches (`CPatch`), each a
rewrite of one piece of that C, applied by `apply_patches` and recorded in the manifest by
name, applied or not. A patch whose pattern is not found (a CasADi version that emits other
C) leaves the code as CasADi wrote it, correct but slower, with a `PatchWarning`.

DENSE_KERNEL replaces CasADi's dense matrix product, whose innermost loop accumulates into
memory that may alias its inputs; the replacement accumulates in a register, which lets gcc
vectorise the rail–slab products. The sums are reassociated (-fassociative-math): results
differ from the interpreted functions at round-off level (≈ 1e-12 relative), which the tests
check. generator/newton.py adds WHEEL_SINCOS_CACHE.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca

from fstdyn.generated.manifest import CompiledLibrary, PatchRecord
from fstdyn.generated.store import cpu_id

CFLAGS = ["-O3", "-march=native", "-fno-math-errno", "-fassociative-math", "-fno-signed-zeros",
          "-fno-trapping-math", "-fPIC", "-shared"]

_DENSE_KERNEL = '''void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,
    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {
  /* fstdyn: register accumulators, so that gcc vectorises the products */
  casadi_int i, j, k;
  if (tr) {
    for (i=0; i<ncol_y; ++i) {
      for (j=0; j<ncol_x; ++j) {
        casadi_real acc = 0;
        for (k=0; k<nrow_x; ++k) acc += x[k + j*nrow_x] * y[k + i*nrow_x];
        z[j + i*ncol_x] += acc;
      }
    }
  } else if (nrow_x == 1) {
    for (i=0; i<ncol_y; ++i) {
      casadi_real acc = 0;
      for (k=0; k<ncol_x; ++k) acc += x[k] * y[k + i*ncol_x];
      z[i] += acc;
    }
  } else {
    for (i=0; i<ncol_y; ++i) {
      for (k=0; k<ncol_x; ++k) {
        casadi_real yk = y[k + i*ncol_x];
        for (j=0; j<nrow_x; ++j) z[j + i*nrow_x] += x[j + k*nrow_x] * yk;
      }
    }
  }
}
'''
_KERNEL_RE = re.compile(
    r"void casadi_mtimes_dense\(const casadi_real\* x, casadi_int nrow_x, casadi_int ncol_x,\s*"
    r"const casadi_real\* y, casadi_int ncol_y, casadi_real\* z, casadi_int tr\) \{\n.*?\n\}\n", re.S)




class PatchWarning(UserWarning):
    """An expected patch of the generated C did not apply."""


@dataclass(frozen=True)
class CPatch:
    """A named rewrite of the C that CasADi generates: `pattern` finds the code it replaces
    (expected exactly once), `rewrite` returns the code put in its place."""
    name: str
    replaces: str                          # what the pattern finds, in words
    why: str                               # what the rewrite buys (lost when it does not apply)
    pattern: re.Pattern
    rewrite: Callable[[re.Match], str]


def apply_patches(src: str, patches: tuple[CPatch, ...]) -> tuple[str, tuple[PatchRecord, ...]]:
    """Apply each patch once, in order; (source, one record per patch). A patch whose pattern
    is absent leaves the source unchanged and warns (PatchWarning)."""
    records = []
    for patch in patches:
        src, n = patch.pattern.subn(patch.rewrite, src, count=1)
        if n == 0:
            warnings.warn(f"C patch '{patch.name}' not applied: {patch.replaces} was not found "
                          f"in the C that CasADi {ca.__version__} generated; the library is built "
                          f"without it (it {patch.why})", PatchWarning, stacklevel=2)
        records.append(PatchRecord(name=patch.name, applied=n == 1))
    return src, tuple(records)


DENSE_KERNEL = CPatch(
    name="dense_kernel",
    replaces="CasADi's casadi_mtimes_dense",
    why="accumulates in registers, so that gcc vectorises the rail–slab products",
    pattern=_KERNEL_RE, rewrite=lambda _: _DENSE_KERNEL)


def c_source(functions: dict[str, ca.Function], name: str,
             plain: dict[str, ca.Function] | None = None,
             with_sparsity: tuple[str, ...] = ()) -> str:
    """C code of the functions and their forward derivatives, plus `plain` functions without
    derivatives (e.g. jac_dae_idas, which CasADi finds by name), those named in `with_sparsity`
    with their Jacobian sparsity; unpatched."""
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions.values():
        cg.add(f, True)              # with its Jacobian sparsity: saves a dense colouring at start
        cg.add(f.forward(1))          # fwd1_<name>: exact Jacobian–vector products
    for n, f in (plain or {}).items():
        cg.add(f, n in with_sparsity)
    return cg.dump()


def compile_library(functions: dict[str, ca.Function], folder: Path, name: str = "compiled",
                    plain: dict[str, ca.Function] | None = None,
                    with_sparsity: tuple[str, ...] = (),
                    patches: tuple[CPatch, ...] = (DENSE_KERNEL,)) -> CompiledLibrary:
    """Write <name>.c, patch it (`patches`, see apply_patches) and compile <name>.so in
    `folder`; the manifest's record of the library.

    Never raises for a missing or failing compiler: the record says why, and the runtime then
    uses the interpreted functions.
    """
    symbols = tuple(sorted([*functions, *(plain or {})]))
    rec = dict(functions=symbols, library=None, cflags=tuple(CFLAGS), cpu=cpu_id())
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        return CompiledLibrary(**rec, error="no C compiler (gcc/cc) on PATH")
    src, applied = apply_patches(c_source(functions, name, plain, with_sparsity), patches)
    c_path, so_path = folder / f"{name}.c", folder / f"{name}.so"
    c_path.write_text(src)
    t0 = time.perf_counter()
    proc = subprocess.run([gcc, *CFLAGS, str(c_path), "-o", str(so_path), "-lm"],
                          capture_output=True, text=True)
    rec.update(compile_seconds=round(time.perf_counter() - t0, 2), patches=applied)
    c_path.unlink()                                       # the source is reproducible; keep it small
    if proc.returncode != 0:
        return CompiledLibrary(**rec, error=f"{Path(gcc).name} failed: {proc.stderr.strip()[-300:]}")
    return CompiledLibrary(**{**rec, "library": so_path.name})
