"""Compile emitted functions to C with gcc: the fast path of the runtime.

CasADi's generated C is used as it is, except its dense matrix product, whose innermost loop
accumulates into memory that may alias its inputs; the replacement below accumulates in a
register, which lets gcc vectorise the rail–slab products (about 5× faster on the default
model). The sums are reassociated (-fassociative-math): results differ from the interpreted
functions at round-off level (≈ 1e-12 relative), which the tests check.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import time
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


def c_source(functions: dict[str, ca.Function], name: str,
             plain: dict[str, ca.Function] | None = None,
             with_sparsity: tuple[str, ...] = ()) -> tuple[str, bool]:
    """C code of the functions and their forward derivatives, plus `plain` functions without
    derivatives (e.g. jac_dae_idas, which CasADi finds by name), those named in `with_sparsity`
    with their Jacobian sparsity; (source, kernel replaced)."""
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for f in functions.values():
        cg.add(f, True)              # with its Jacobian sparsity: saves a dense colouring at start
        cg.add(f.forward(1))          # fwd1_<name>: exact Jacobian–vector products
    for n, f in (plain or {}).items():
        cg.add(f, n in with_sparsity)
    src = cg.dump()
    new, n = _KERNEL_RE.subn(lambda _: _DENSE_KERNEL, src, count=1)
    return new, n == 1


def compile_library(functions: dict[str, ca.Function], folder: Path, name: str = "compiled",
                    plain: dict[str, ca.Function] | None = None,
                    with_sparsity: tuple[str, ...] = (),
                    patches: dict[str, Callable[[str], tuple[str, bool]]] | None = None) -> CompiledLibrary:
    """Write <name>.c and compile <name>.so in `folder`; the manifest's record of the library.
    `patches`: name -> function of the C source returning (new source, applied); the record
    lists each with whether it applied (generator/newton.py's cache of the wheel sines).

    Never raises for a missing or failing compiler: the record says why, and the runtime then
    uses the interpreted functions.
    """
    symbols = tuple(sorted([*functions, *(plain or {})]))
    rec = dict(functions=symbols, library=None, cflags=tuple(CFLAGS), cpu=cpu_id())
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        return CompiledLibrary(**rec, error="no C compiler (gcc/cc) on PATH")
    src, patched = c_source(functions, name, plain, with_sparsity)
    applied = [PatchRecord("dense_kernel", patched)]
    for pname, patch in (patches or {}).items():
        src, ok = patch(src)
        applied.append(PatchRecord(pname, ok))
    c_path, so_path = folder / f"{name}.c", folder / f"{name}.so"
    c_path.write_text(src)
    t0 = time.perf_counter()
    proc = subprocess.run([gcc, *CFLAGS, str(c_path), "-o", str(so_path), "-lm"],
                          capture_output=True, text=True)
    rec.update(compile_seconds=round(time.perf_counter() - t0, 2), patches=tuple(applied))
    c_path.unlink()                                       # the source is reproducible; keep it small
    if proc.returncode != 0:
        return CompiledLibrary(**rec, error=f"{Path(gcc).name} failed: {proc.stderr.strip()[-300:]}")
    return CompiledLibrary(**{**rec, "library": so_path.name})
