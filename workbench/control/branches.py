"""How the controller step and the closed loop are cut into generated code: branches evaluated
only where taken, with explicit inputs, and the element-wise glue between the calls as SX.

``ca.if_else(c, a, b, True)`` builds its two branch Functions from the free symbols of ``a`` and
``b``: each branch recomputes everything upstream of it from the graph's inputs -- the guards,
the gradient, an earlier branch -- every time it runs, and when the same value is also needed
outside the branch it is computed twice.  :func:`call_if` takes the branches as Functions of
explicit arguments instead, so a branch runs its own work and nothing else.

The guards, selects and packing around the calls are MX element-wise operations; generated as
MX each becomes a loop over a work vector (a range test of 12 numbers is a fill, a fabs loop, a
compare loop and a dot product with ones).  :func:`sx_block` evaluates such a stretch as one SX
Function: straight-line scalar code with the same operations in the same order.
"""

from __future__ import annotations

import casadi as ca


def call_if(name: str, cond, f_true: ca.Function, f_false: ca.Function, args: list) -> list:
    """``f_true(*args)`` where ``cond`` is non-zero, else ``f_false(*args)`` (a CasADi Switch:
    only the branch taken runs).  Both branches take ``args`` and have the same outputs."""
    sw = ca.Function.if_else(name, f_true, f_false)
    return sw.call([cond] + list(args))


def keep_or_reset(name: str, shape: tuple[int, int], value) -> tuple[ca.Function, ca.Function]:
    """The branches (keep, reset) of a reset through :func:`call_if`: x -> x and x -> ``value``,
    as SX Functions (the keep branch is straight-line loads and stores: about half the
    instructions of the copy loop an MX identity generates)."""
    x = ca.SX.sym("x", *shape)
    return (ca.Function(name + "_keep", [x], [x]), ca.Function(name + "_reset", [x], [ca.SX(ca.DM(value))]))


def sx_block(name: str, outputs: list, inputs: list, *, unless=None, given: tuple = ()) -> list:
    """The MX expressions ``outputs``, functions of the MX values ``inputs`` (symbols, or outputs
    of calls), as ONE call of an SX Function ``name`` (their graph between ``inputs`` and
    ``outputs`` expanded).  Every symbol the outputs depend on must be among (or behind) the
    inputs; parametric gathers (``select_column``) have no SX form and stay outside.

    With ``unless`` (a 0/1 value among the inputs) and ``given`` (pairs (expression, value): an
    input or an expression of the outputs' graph, and what it equals wherever ``unless`` is 0):
    two branches through :func:`call_if`, the block as written where ``unless`` is 1 and, where
    it is 0, the block with the ``given`` values put in, so the selects on them fold away (a
    select on a 0/1 value is two selects and an add)."""
    inputs = list(inputs)
    syms = [ca.MX.sym(f"i{k}", v.sparsity()) for k, v in enumerate(inputs)]
    f = ca.Function(name, syms, ca.graph_substitute(list(outputs), inputs, syms)).expand()
    # only the inputs the block reads are passed (each argument is a pointer set up per call)
    xs = f.sx_in()
    out = ca.veccat(*f.call(xs))
    keep = [k for k, x in enumerate(xs) if x.numel() and ca.depends_on(out, x)]
    inputs, syms = [inputs[k] for k in keep], [syms[k] for k in keep]
    f = ca.Function(name, [xs[k] for k in keep], f.call(xs))
    if unless is None:
        return f.call(inputs)
    # an input's value goes into the expanded block, an inner expression's into the MX graph
    at = {k: v for e, v in given for k, x in enumerate(inputs) if ca.is_equal(x, e)}
    inner = [(e, v) for e, v in given if not any(ca.is_equal(x, e) for x in inputs)]
    outs = ca.graph_substitute(list(outputs), [e for e, _ in inner], [v for _, v in inner]) if inner else outputs
    g = ca.Function(name, syms, ca.graph_substitute(list(outs), inputs, syms)).expand()
    xs = g.sx_in()
    fast = ca.Function(name + "_given", xs, ca.substitute(g.call(xs), [xs[k] for k in at],
                                                          [ca.SX(v) for v in at.values()]))
    return call_if(name + "_branch", unless, f, fast, inputs)
