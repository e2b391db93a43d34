"""CasADi SX functions as plain Python functions, for scalar-sized hot loops.

A CasADi call from Python costs ~25 us of argument conversion, which is most
of the simulator's time on a 2-state system. An SXFunction is a straight-line
algorithm; it is turned here into Python source once, and runs in ~1 us.
Operations outside the table fall back to the CasADi function itself.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

_OPS = {
    ca.OP_ADD: "{0} + {1}", ca.OP_SUB: "{0} - {1}", ca.OP_MUL: "{0} * {1}",
    ca.OP_DIV: "{0} / {1}", ca.OP_NEG: "-{0}", ca.OP_TWICE: "2.0 * {0}", ca.OP_SQ: "{0} * {0}",
    ca.OP_INV: "1.0 / {0}", ca.OP_POW: "{0} ** {1}", ca.OP_CONSTPOW: "{0} ** {1}",
    ca.OP_SQRT: "_m.sqrt({0})", ca.OP_EXP: "_m.exp({0})", ca.OP_LOG: "_m.log({0})",
    ca.OP_SIN: "_m.sin({0})", ca.OP_COS: "_m.cos({0})", ca.OP_TAN: "_m.tan({0})",
    ca.OP_ASIN: "_m.asin({0})", ca.OP_ACOS: "_m.acos({0})", ca.OP_ATAN: "_m.atan({0})",
    ca.OP_ATAN2: "_m.atan2({0}, {1})", ca.OP_SINH: "_m.sinh({0})", ca.OP_COSH: "_m.cosh({0})",
    ca.OP_TANH: "_m.tanh({0})", ca.OP_FABS: "abs({0})", ca.OP_FMIN: "min({0}, {1})",
    ca.OP_FMAX: "max({0}, {1})", ca.OP_FLOOR: "_m.floor({0})", ca.OP_CEIL: "_m.ceil({0})",
    ca.OP_SIGN: "(({0} > 0) - ({0} < 0))", ca.OP_ASSIGN: "{0}",
    ca.OP_LT: "float({0} < {1})", ca.OP_LE: "float({0} <= {1})", ca.OP_EQ: "float({0} == {1})",
    ca.OP_NE: "float({0} != {1})", ca.OP_NOT: "float(not {0})",
    ca.OP_AND: "float(bool({0}) and bool({1}))", ca.OP_OR: "float(bool({0}) or bool({1}))",
    ca.OP_IF_ELSE_ZERO: "({1} if {0} else 0.0)",
}


def python_function(f: ca.Function):
    """A Python callable computing ``f`` (numpy arrays in, 1-D numpy arrays out).

    Returns ``f`` itself if it is not an SX function or uses an operation
    outside the table.
    """
    try:
        n = f.n_instructions()
    except RuntimeError:
        return f
    lines = []
    outs = [f.sparsity_out(i) for i in range(f.n_out())]
    for k in range(n):
        op, i_in, i_out = f.instruction_id(k), f.instruction_input(k), f.instruction_output(k)
        if op == ca.OP_INPUT:
            lines.append(f"w{i_out[0]} = float(a{i_in[0]}[{i_in[1]}])")
        elif op == ca.OP_OUTPUT:
            row = outs[i_out[0]].row()[i_out[1]] + outs[i_out[0]].size1() * \
                outs[i_out[0]].get_col()[i_out[1]]
            lines.append(f"r{i_out[0]}[{row}] = w{i_in[0]}")
        elif op == ca.OP_CONST:
            lines.append(f"w{i_out[0]} = {float(f.instruction_constant(k))!r}")
        elif op in _OPS:
            args = [f"w{j}" for j in i_in]
            lines.append(f"w{i_out[0]} = " + _OPS[op].format(*args))
        else:
            return f
    head = [f"r{i} = _np.zeros({outs[i].numel()})" for i in range(f.n_out())]
    ret = "r0" if f.n_out() == 1 else "(" + ", ".join(f"r{i}" for i in range(f.n_out())) + ",)"
    args = ", ".join(f"a{i}" for i in range(f.n_in()))
    src = f"def _f({args}):\n" + "\n".join("    " + s for s in head + lines) + f"\n    return {ret}\n"
    scope = {"_m": math, "_np": np, "inf": math.inf, "nan": math.nan}
    exec(compile(src, f"<vdbvp.pyfun {f.name()}>", "exec"), scope)
    fn = scope["_f"]
    fn.casadi = f
    return fn
