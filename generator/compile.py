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

Jacobian sparsity: CasADi asks an external function for the pattern of each Jacobian block
through the symbol jac_<name>_sparsity_out, and assumes a block dense when the library has none.
Only the functions named in `with_sparsity` carry it (`sparsity_c`): the ode (CVODES and the
dynamic design ask for its t, x and p blocks when they build an integrator) and daeF (IDAS asks
for its x and z blocks). The patterns are the ones CasADi would write, stored by runs of
consecutive rows and expanded on first use: CasADi's own tables (cg.add(f, True)) spell out
every nonzero, 6 million for dxdot/dp of the default model, which made the library 96 % tables.
"""
from __future__ import annotations

import itertools
import re
import shutil
import subprocess
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import casadi as ca
import numpy as np

from fstdyn.generated.manifest import CompiledLibrary, PatchRecord
from fstdyn.generated.store import cpu_id

#: Flags of the hand-written units that must round as written (start_library's `exact`).
EXACT_CFLAGS = ["-O3", "-march=native", "-ffp-contract=off", "-fPIC"]
CFLAGS = ["-O3", "-march=native", "-fno-math-errno", "-fassociative-math", "-fno-signed-zeros",
          "-fno-trapping-math", "-fPIC", "-shared"]
_UNIT_CFLAGS = [f for f in CFLAGS if f != "-shared"]          # each unit's, before the link

_DENSE_KERNEL = '''typedef double fstdyn_v4 __attribute__((vector_size(32)));
static inline fstdyn_v4 fstdyn_ld(const double* p) { fstdyn_v4 v; __builtin_memcpy(&v, p, sizeof v); return v; }
static inline void fstdyn_st(double* p, fstdyn_v4 v) { __builtin_memcpy(p, &v, sizeof v); }
/* a dot product with four vector accumulators: one accumulator makes the sum a chain of
   dependent additions, each waiting for the last (the wheels' rail displacements, 16 sums
   over 2N terms, are such products) */
static inline casadi_real fstdyn_dot(const casadi_real* a, const casadi_real* b, casadi_int n) {
  fstdyn_v4 s0 = {0, 0, 0, 0}, s1 = s0, s2 = s0, s3 = s0;
  casadi_int k = 0;
  casadi_real acc;
  for (; k+16<=n; k+=16) {
    s0 += fstdyn_ld(a+k) * fstdyn_ld(b+k); s1 += fstdyn_ld(a+k+4) * fstdyn_ld(b+k+4);
    s2 += fstdyn_ld(a+k+8) * fstdyn_ld(b+k+8); s3 += fstdyn_ld(a+k+12) * fstdyn_ld(b+k+12);
  }
  s0 = (s0 + s1) + (s2 + s3);
  acc = (s0[0] + s0[1]) + (s0[2] + s0[3]);
  for (; k<n; ++k) acc += a[k] * b[k];
  return acc;
}
void casadi_mtimes_dense(const casadi_real* x, casadi_int nrow_x, casadi_int ncol_x,
    const casadi_real* y, casadi_int ncol_y, casadi_real* z, casadi_int tr) {
  /* fstdyn: register accumulators, so that gcc vectorises the products */
  casadi_int i, j, k;
  if (tr) {
    for (i=0; i<ncol_y; ++i)
      for (j=0; j<ncol_x; ++j) z[j + i*ncol_x] += fstdyn_dot(x + j*nrow_x, y + i*nrow_x, nrow_x);
  } else if (nrow_x == 1) {
    for (i=0; i<ncol_y; ++i) z[i] += fstdyn_dot(x, y + i*ncol_x, ncol_x);
  } else {
    /* blocks of 16 and then 4 rows of z held in vector registers over the whole sum (one
       store per entry, not one per product); each entry sums over k in order, as the plain
       loop does */
    for (i=0; i<ncol_y; ++i) {
      const casadi_real* yi = y + i*ncol_x;
      casadi_real* zi = z + i*nrow_x;
      for (j=0; j+16<=nrow_x; j+=16) {
        fstdyn_v4 a0 = fstdyn_ld(zi+j), a1 = fstdyn_ld(zi+j+4);
        fstdyn_v4 a2 = fstdyn_ld(zi+j+8), a3 = fstdyn_ld(zi+j+12);
        for (k=0; k<ncol_x; ++k) {
          const casadi_real* xk = x + j + k*nrow_x;
          casadi_real yk = yi[k];
          a0 += fstdyn_ld(xk) * yk; a1 += fstdyn_ld(xk+4) * yk;
          a2 += fstdyn_ld(xk+8) * yk; a3 += fstdyn_ld(xk+12) * yk;
        }
        fstdyn_st(zi+j, a0); fstdyn_st(zi+j+4, a1); fstdyn_st(zi+j+8, a2); fstdyn_st(zi+j+12, a3);
      }
      for (; j+4<=nrow_x; j+=4) {
        fstdyn_v4 a0 = fstdyn_ld(zi+j);
        for (k=0; k<ncol_x; ++k) a0 += fstdyn_ld(x + j + k*nrow_x) * yi[k];
        fstdyn_st(zi+j, a0);
      }
      for (; j<nrow_x; ++j) {
        casadi_real acc = zi[j];
        for (k=0; k<ncol_x; ++k) acc += x[j + k*nrow_x] * yi[k];
        zi[j] = acc;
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
    hits = dict.fromkeys((p.name for p in patches), 0)
    src = next(_patched([src], patches, hits))
    return src, _patch_records(patches, hits)


def warn_not_applied(patch: CPatch) -> None:
    warnings.warn(f"C patch '{patch.name}' not applied: {patch.replaces} was not found "
                  f"in the C that CasADi {ca.__version__} generated; the library is built "
                  f"without it (it {patch.why})", PatchWarning, stacklevel=3)


DENSE_KERNEL = CPatch(
    name="dense_kernel",
    replaces="CasADi's casadi_mtimes_dense",
    why="accumulates in registers, so that gcc vectorises the rail–slab products",
    pattern=_KERNEL_RE, rewrite=lambda _: _DENSE_KERNEL)


def c_units(functions: dict[str, ca.Function], plain: dict[str, ca.Function] | None = None,
            with_sparsity: tuple[str, ...] = (), forward: tuple[str, ...] | None = None,
            with_functions: bool = True):
    """The library's C as three translation units, yielded one at a time (so that the first
    compiles while the next is generated) and compiled side by side: the `functions` (the
    right-hand side and the outputs), the `plain` ones (without derivatives, e.g. jac_dae_idas,
    which CasADi finds by name), each with the Jacobian sparsity of those named in
    `with_sparsity` (`sparsity_c`); then the forward derivatives fwd1_<name> of the
    `functions` named in `forward` (all of them if None; exact Jacobian–vector products).
    with_functions=False leaves out the unit of the `functions` themselves (a library that links
    the one that has them), their sparsity then going with the plain unit. Unpatched. Each unit holds its own copy of the static
    helpers and constants it uses. All at CFLAGS: the IDAS unit compiles in about 60 % of the
    time at -O2, but IDAS then ran 1.2x slower, and fwd1_ode (the design optimisation's
    sensitivities) 1.5x."""
    for stem, group in (("main", functions if with_functions else {}), ("plain", plain or {})):
        if not group:
            continue
        cg = ca.CodeGenerator(f"{stem}.c", {"with_header": False})   # its name prefixes exports
        for f in group.values():
            cg.add(f, False)
        held = {**group, **({} if with_functions or stem == "main" else functions)}
        yield cg.dump() + "".join(sparsity_c(held[n]) for n in with_sparsity if n in held)
    names = [n for n in functions if forward is None or n in forward]
    if not names:
        return
    cg = ca.CodeGenerator("fwd.c", {"with_header": False})
    for n in names:
        cg.add(functions[n].forward(1), False)
    yield cg.dump()


def c_source(functions: dict[str, ca.Function], plain: dict[str, ca.Function] | None = None,
             with_sparsity: tuple[str, ...] = ()) -> str:
    """The units of `c_units` as one C file (it compiles as one: no symbol is defined twice
    except the static ones, which the units then share)."""
    return "\n".join(c_units(functions, plain, with_sparsity))


def jacobian_blocks(f: ca.Function) -> list[ca.Sparsity]:
    """The (non-compact) pattern of every Jacobian block of f, output-major (the order of
    jac_<name>_sparsity_out). Computed without CasADi's hierarchical sparsity: on the default
    model's dxdot/dp that took 14 s, plain forward/reverse sweeps 1.4 s, for the same pattern."""
    return [block_sparsity(f, o, i) for o in range(f.n_out()) for i in range(f.n_in())]


def block_sparsity(f: ca.Function, o: int, i: int) -> ca.Sparsity:
    """The (non-compact) pattern of d(output o)/d(input i) of f, by plain forward/reverse
    sweeps (jacobian_blocks)."""
    hierarchical = ca.GlobalOptions.getHierarchicalSparsity()
    ca.GlobalOptions.setHierarchicalSparsity(False)
    try:
        return f.jac_sparsity(o, i, False)
    finally:
        ca.GlobalOptions.setHierarchicalSparsity(hierarchical)


def row_runs(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    """A pattern by runs of consecutive rows: (first run of each column, ncol + 1 entries;
    (first row, length) of each run)."""
    colind, row = np.array(sp.colind(), np.int64), np.array(sp.row(), np.int64)
    new = np.ones(row.size, bool)
    new[1:] = np.diff(row) != 1
    new[colind[:-1][colind[:-1] < colind[1:]]] = True     # a run never crosses a column
    starts = np.flatnonzero(new)
    lengths = np.diff(np.append(starts, row.size))
    col_runs = np.searchsorted(starts, colind)             # runs before each column's first entry
    return col_runs, np.column_stack([row[starts], lengths]).ravel()


_SPARSITY_C = """
/* fstdyn: the Jacobian sparsity of {name}, block by block, expanded on first use from runs of
   consecutive rows (CasADi's compressed form: nrow, ncol, colind[ncol+1], row[nnz]) */
static const casadi_int fstdyn_jsp_{name}_head[{n_blocks}][4] = {{{heads}}};  /* nrow, ncol, nnz, offset */
static const casadi_int fstdyn_jsp_{name}_data[{n_data}] = {{{data}}};
static const casadi_int* fstdyn_jsp_{name}_done[{n_blocks}];

CASADI_SYMBOL_EXPORT const casadi_int* jac_{name}_sparsity_out(casadi_int i) {{
  const casadi_int *h, *col_runs, *runs;
  casadi_int *sp, c, r, k, n;
  const casadi_int* done;
  if (i < 0 || i >= {n_blocks}) return 0;
  done = __atomic_load_n(&fstdyn_jsp_{name}_done[i], __ATOMIC_ACQUIRE);
  if (done) return done;
  h = fstdyn_jsp_{name}_head[i];
  col_runs = fstdyn_jsp_{name}_data + h[3];
  runs = col_runs + h[1] + 1;
  sp = (casadi_int*)malloc((3 + h[1] + h[2]) * sizeof(casadi_int));
  if (!sp) return 0;
  sp[0] = h[0];
  sp[1] = h[1];
  for (c = 0, n = 0; c < h[1]; ++c) {{
    sp[2 + c] = n;
    for (r = col_runs[c]; r < col_runs[c + 1]; ++r)
      for (k = 0; k < runs[2 * r + 1]; ++k) sp[3 + h[1] + n++] = runs[2 * r] + k;
  }}
  sp[2 + h[1]] = n;
  done = 0;           /* another thread may have expanded it meanwhile: keep the first */
  if (!__atomic_compare_exchange_n(&fstdyn_jsp_{name}_done[i], &done, sp, 0, __ATOMIC_ACQ_REL,
                                   __ATOMIC_ACQUIRE)) {{
    free(sp);
    return done;
  }}
  return sp;
}}
"""


def sparsity_c(f: ca.Function) -> str:
    """C of jac_<name>_sparsity_out for f: every block's pattern exactly as CasADi computes it
    (an external function's Jacobian sparsity must answer every block it is asked; a missing
    one is taken as dense), stored as runs of consecutive rows."""
    heads, data = [], []
    offset = 0
    for sp in jacobian_blocks(f):
        col_runs, runs = row_runs(sp)
        heads.append(f"{{{sp.size1()}, {sp.size2()}, {sp.nnz()}, {offset}}}")
        data.append(np.concatenate([col_runs, runs]))
        offset += data[-1].size
    flat = np.concatenate(data)
    return "\n#include <stdlib.h>\n" + _SPARSITY_C.format(
        name=f.name(), n_blocks=len(heads), heads=", ".join(heads), n_data=max(flat.size, 1),
        data=",".join(map(str, flat.tolist())) or "0")


def _patched(units, patches: tuple[CPatch, ...], hits: dict[str, int]):
    """The units, each with every patch applied where it holds the pattern (the IDAS cache: one
    unit), counting the hits per patch."""
    for unit in units:
        for patch in patches:
            unit, n = patch.pattern.subn(patch.rewrite, unit, count=1)
            hits[patch.name] += n
        yield unit


def _patch_records(patches: tuple[CPatch, ...], hits: dict[str, int]) -> tuple[PatchRecord, ...]:
    for patch in patches:
        if not hits[patch.name]:
            warn_not_applied(patch)
    return tuple(PatchRecord(p.name, hits[p.name] > 0) for p in patches)


def _start_compiling(units, folder: Path, name: str, gcc: str,
                     link: tuple[str, ...] = ()) -> Callable[[], str | None]:
    """Start gcc on each (C text, flags) of `units` as soon as it comes, side by side, in
    `folder`; the returned function waits, links <name>.so (with the extra arguments `link`)
    and returns None, or gcc's error. The .c and .o files are removed either way."""
    jobs = []
    for unit, flags in units:
        c_path, o_path = folder / f"{name}_{len(jobs)}.c", folder / f"{name}_{len(jobs)}.o"
        c_path.write_text(unit)
        jobs.append((c_path, o_path, subprocess.Popen(
            [gcc, *flags, "-c", str(c_path), "-o", str(o_path)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)))

    def finish() -> str | None:
        errors = []
        for _, _, proc in jobs:
            err = proc.communicate()[1]                   # waits, and closes the pipe
            errors.append(err if proc.returncode else None)
        linked = None
        if not any(errors):
            linked = subprocess.run([gcc, "-shared", *(str(o) for _, o, _ in jobs), *link, "-o",
                                     str(folder / f"{name}.so"), "-lm"], capture_output=True, text=True)
        for c_path, o_path, _ in jobs:                # reproducible: keep the artefact small
            c_path.unlink()
            o_path.unlink(missing_ok=True)
        failed = next((e for e in errors if e), None) or (linked.stderr if linked.returncode else None)
        return None if failed is None else f"{Path(gcc).name} failed: {failed.strip()[-300:]}"
    return finish


def _compiler() -> str | None:
    return shutil.which("gcc") or shutil.which("cc")


#: What a library record says when there is no compiler.
NO_COMPILER = "no C compiler (gcc/cc) on PATH"


def start_library(functions: dict[str, ca.Function], folder: Path, name: str = "compiled",
                  plain: dict[str, ca.Function] | None = None,
                  with_sparsity: tuple[str, ...] = (),
                  patches: tuple[CPatch, ...] = (DENSE_KERNEL,),
                  exact: dict[str, str] | None = None,
                  forward: tuple[str, ...] | None = None) -> Callable[[], CompiledLibrary]:
    """Generate the C units of the library (`c_units`), patch them (`patches`, see
    patch_units) and start compiling each in `folder` as soon as it is written; the returned
    function waits for the compilers, links <name>.so and returns the manifest's record of the
    library. Meanwhile the caller may do other work (the store writes the functions' files).
    `exact` maps the names of hand-written functions to C units compiled without the
    fast-math flags (zhai.EXACT_CFLAGS: each operation rounds as written), e.g. zhai_steps.

    Never raises for a missing or failing compiler: the record says why, and the runtime then
    uses the interpreted functions.
    """
    symbols = tuple(sorted([*functions, *(plain or {}), *(exact or {})]))
    rec = dict(functions=symbols, library=None, cflags=tuple(CFLAGS), cpu=cpu_id())
    gcc = _compiler()
    if gcc is None:
        return lambda: CompiledLibrary(**rec, error=NO_COMPILER)
    t0 = time.perf_counter()
    hits = dict.fromkeys((p.name for p in patches), 0)
    units = itertools.chain(           # each starts compiling while the next is generated
        ((u, _UNIT_CFLAGS) for u in _patched(c_units(functions, plain, with_sparsity, forward), patches, hits)),
        ((u, EXACT_CFLAGS) for u in (exact or {}).values()))
    waiting = _start_compiling(units, folder, name, gcc)
    rec["patches"] = _patch_records(patches, hits)          # every unit generated by now

    def finish() -> CompiledLibrary:
        failed = waiting()
        rec["compile_seconds"] = round(time.perf_counter() - t0, 2)
        if failed is not None:
            return CompiledLibrary(**rec, error=failed)
        return CompiledLibrary(**{**rec, "library": f"{name}.so"})
    return finish


def library_sources(functions: dict[str, ca.Function], name: str,
                    plain: dict[str, ca.Function] | None = None,
                    with_sparsity: tuple[str, ...] = (),
                    patches: tuple[CPatch, ...] = (DENSE_KERNEL,),
                    forward: tuple[str, ...] | None = None) -> tuple[list[str], CompiledLibrary]:
    """The patched C units of a library compiled on first use (compile_sources) and its record
    for the manifest: the functions, the file <name>.so it will be, the flags and patches
    (`library` set, `compile_seconds` None: not compiled yet). The `functions` themselves are
    not in it: it links the library that has them (compile_sources `link_with`), and holds
    their forward derivatives and Jacobian sparsity."""
    hits = dict.fromkeys((p.name for p in patches), 0)
    units = list(_patched(c_units(functions, plain, with_sparsity, forward, with_functions=False),
                          patches, hits))
    fwd = [f"fwd1_{n}" for n in functions if forward is None or n in forward]
    rec = CompiledLibrary(functions=tuple(sorted([*(plain or {}), *fwd])), library=f"{name}.so", cflags=tuple(CFLAGS), cpu=cpu_id(),
                          patches=_patch_records(patches, hits))
    return units, rec


def compile_sources(units: list[str], folder: Path, name: str, link_with: Path) -> str | None:
    """Compile the C units of library_sources side by side in `folder` and link <name>.so there
    against the library `link_with`, by its absolute path; None, or why not (no compiler, gcc's
    error). By path, not by name: the dynamic loader takes a library already loaded under the
    same name for it, and every model's library has the same file name."""
    gcc = _compiler()
    if gcc is None:
        return NO_COMPILER
    # --no-as-needed: no symbol of it is used here, but dlsym looks up the functions through it
    link = ("-Wl,--no-as-needed", str(Path(link_with).resolve()))
    return _start_compiling(((u, _UNIT_CFLAGS) for u in units), folder, name, gcc, link)()


def compile_library(*args, **kwargs) -> CompiledLibrary:
    """start_library(...) and wait for it: the manifest's record of the library."""
    return start_library(*args, **kwargs)()
