"""Compiled loops around the library's generated functions: many evaluations per call from Python.

Each loop is a hand-written C function in the model's library beside the functions CasADi
generated, with CasADi's external-function interface (names, dense shapes, work sizes), so that
the runtime calls it like any of them (casadi.external). Zhai's step loops are in
generator/zhai.py; `outputs_columns` here evaluates the outputs at many states per call: the
outputs of a chunk then cost one Python call per COLUMNS states instead of one per state,
whose Python was about as long as the outputs' own arithmetic.
"""
from __future__ import annotations

from string import Template

#: The C preamble of a loop's unit: CasADi's types, as its generated code defines them.
HEADER = r"""
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int long long int
#endif
#ifndef CASADI_SYMBOL_EXPORT
#define CASADI_SYMBOL_EXPORT
#endif
"""

COLUMNS_NAME = "outputs_columns"
COLUMNS = 50            # states per call of outputs_columns
COLUMNS_INPUTS = ("t", "X", "p", "n")
COLUMNS_OUTPUTS = ("Y",)

_INTERFACE = r"""
${sparsities}
CASADI_SYMBOL_EXPORT casadi_int ${name}_n_in(void) { return ${n_in}; }
CASADI_SYMBOL_EXPORT casadi_int ${name}_n_out(void) { return ${n_out}; }

CASADI_SYMBOL_EXPORT const char* ${name}_name_in(casadi_int i) {
  static const char* names[${n_in}] = {${names_in}};
  return i >= 0 && i < ${n_in} ? names[i] : 0;
}

CASADI_SYMBOL_EXPORT const char* ${name}_name_out(casadi_int i) {
  static const char* names[${n_out}] = {${names_out}};
  return i >= 0 && i < ${n_out} ? names[i] : 0;
}

CASADI_SYMBOL_EXPORT const casadi_int* ${name}_sparsity_in(casadi_int i) {
  static const casadi_int* sp[${n_in}] = {${sp_in}};
  return i >= 0 && i < ${n_in} ? sp[i] : 0;
}

CASADI_SYMBOL_EXPORT const casadi_int* ${name}_sparsity_out(casadi_int i) {
  static const casadi_int* sp[${n_out}] = {${sp_out}};
  return i >= 0 && i < ${n_out} ? sp[i] : 0;
}
"""

_WORK = r"""
int ${callee}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int ${callee}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w);

/* work: ${callee}'s, then ${own} */
CASADI_SYMBOL_EXPORT int ${name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw,
                                     casadi_int *sz_w) {
  casadi_int a = 0, r = 0, iw = 0, w = 0;
  if (${callee}_work(&a, &r, &iw, &w)) return 1;
  if (sz_arg) *sz_arg = ${n_in} + (a > ${callee_in} ? a : ${callee_in});
  if (sz_res) *sz_res = ${n_out} + (r > ${callee_out} ? r : ${callee_out});
  if (sz_iw) *sz_iw = iw;
  if (sz_w) *sz_w = w + ${own_w};
  return 0;
}
"""

_COLUMNS = r"""
static const casadi_int oc_offsets[${n_out}] = {${offsets}};

/* the outputs at the states X[:, s] and times t[s], s < n, into Y[:, s]: output i's entries
   from row oc_offsets[i] */
CASADI_SYMBOL_EXPORT int ${name}(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                                casadi_real* w, int mem) {
  casadi_int s, i, n;
  const casadi_real **oarg = arg + ${n_in};
  casadi_real **ores = res + 1;
  if (!arg[0] || !arg[1]) return 1;
  n = (casadi_int)(arg[3] ? arg[3][0] : 0);
  if (n < 0 || n > ${columns}) return 1;
  oarg[2] = arg[2];
  for (s = 0; s < n; ++s) {
    oarg[0] = arg[0] + s;
    oarg[1] = arg[1] + s * ${nx};
    for (i = 0; i < ${n_out}; ++i) ores[i] = res[0] ? res[0] + s * ${ny} + oc_offsets[i] : 0;
    if (outputs(oarg, ores, iw, w, 0)) return 1;
  }
  return 0;
}
"""


def _dense(rows: int, cols: int) -> str:
    """A dense rows × cols pattern in CasADi's compressed column form (column offsets only)."""
    return "{" + ", ".join(str(v) for v in (rows, cols, *(j * rows for j in range(cols + 1)))) + "}"


def interface(name: str, inputs: dict[str, tuple[int, int]],
              outputs: dict[str, tuple[int, int]]) -> str:
    """The CasADi external-function interface of `name`: its inputs' and outputs' names and
    dense shapes (rows, columns)."""
    sps = {}                                     # one static array per distinct shape
    for shape in (*inputs.values(), *outputs.values()):
        sps.setdefault(shape, f"loop_sp_{len(sps)}")
    decl = "\n".join(f"static const casadi_int {v}[{3 + c}] = {_dense(r, c)};"
                     for (r, c), v in sps.items())
    quoted = lambda names: ", ".join(f'"{n}"' for n in names)  # noqa: E731
    return Template(_INTERFACE).substitute(
        name=name, sparsities=decl, n_in=len(inputs), n_out=len(outputs),
        names_in=quoted(inputs), names_out=quoted(outputs),
        sp_in=", ".join(sps[s] for s in inputs.values()),
        sp_out=", ".join(sps[s] for s in outputs.values()))


def work(name: str, callee: str, n_in: int, n_out: int, callee_in: int, callee_out: int,
         own: str, own_w: str) -> str:
    """`name`_work: the callee's work sizes (the loop calls it with the argument and result
    arrays past its own), then `own_w` doubles of the loop's own (`own` says what they are)."""
    return Template(_WORK).substitute(name=name, callee=callee, n_in=n_in, n_out=n_out,
                                      callee_in=callee_in, callee_out=callee_out, own=own,
                                      own_w=own_w)


def columns_c_source(n_x: int, n_p: int, output_sizes: list[int], columns: int = COLUMNS) -> str:
    """The C unit of outputs_columns for a model of n_x states, n_p parameters and outputs of
    these sizes: inputs t (1 × columns, s), X (n_x × columns), p, n (<= columns); output Y (the
    outputs' entries one after the other × columns; columns past n untouched)."""
    ny = sum(output_sizes)
    offsets = [sum(output_sizes[:i]) for i in range(len(output_sizes))]
    shapes = dict(zip(COLUMNS_INPUTS, [(1, columns), (n_x, columns), (n_p, 1), (1, 1)]))
    outs = dict(zip(COLUMNS_OUTPUTS, [(ny, columns)]))
    return (f"/* fstdyn: the outputs at {columns} states per call (generator/c_loops.py) */"
            + HEADER + interface(COLUMNS_NAME, shapes, outs)
            + work(COLUMNS_NAME, "outputs", len(COLUMNS_INPUTS), len(COLUMNS_OUTPUTS), 3,
                   len(output_sizes), "nothing", "0")
            + Template(_COLUMNS).substitute(name=COLUMNS_NAME, n_in=len(COLUMNS_INPUTS),
                                            n_out=len(output_sizes), columns=columns, nx=n_x,
                                            ny=ny, offsets=", ".join(map(str, offsets))))
