"""Proof (sympy) that the root of eq. (36)/(40) with its factor 1/6 solves a x^T x + b^T x + c = 0 in R^6.

The chapter's root is x = -b/(2a) + sigma * sqrt((b^T b - 4 a c)/6)/(2a) * 1 (1 = ones(6)).  Writing
x = x_v + s 1 with x_v = -b/(2a) gives, for any b in R^n,

    a x^T x + b^T x + c = n a s^2 + (2 a x_v + b)^T 1 s + (a x_v^T x_v + b^T x_v + c)
                        = n a s^2 - (b^T b - 4 a c)/(4 a)

(the linear term vanishes because 2 a x_v + b = 0), so the roots along 1 are
s = +- sqrt((b^T b - 4ac)/n)/(2a): the factor is 1/n, i.e. 1/6 in R^6.  Without it the polynomial
is left at (n - 1)(b^T b - 4ac)/(4a) = 5 (b^T b - 4ac)/(4a), which is zero only on the boundary
b^T b = 4ac.  Run ``python derivations/root_1_6.py`` to print the residuals and the LaTeX.
"""

from __future__ import annotations

import sympy as sp


def polynomial_at_root(n: int = 6, factor: int | None = None, sigma: int = 1) -> sp.Expr:
    """a x^T x + b^T x + c at x = -b/(2a) + sigma sqrt((b^T b - 4ac)/factor)/(2a) 1, simplified.

    ``factor`` defaults to n (the 1/6 of eq. (36) for n = 6); ``factor = 1`` drops it.  The
    discriminant is kept as a positive symbol Delta = b^T b - 4ac (c is eliminated through it),
    so the square root is real: the case the root is meant for."""
    factor = n if factor is None else factor
    a, Delta = sp.symbols("a Delta", positive=True)
    b = sp.Matrix(sp.symbols(f"b1:{n + 1}", real=True))
    bb = (b.T * b)[0, 0]
    c = (bb - Delta) / (4 * a)                     # so that b^T b - 4 a c = Delta
    one = sp.ones(n, 1)
    x = -b / (2 * a) + sigma * sp.sqrt(Delta / factor) / (2 * a) * one
    val = a * (x.T * x)[0, 0] + (b.T * x)[0, 0] + c
    return sp.simplify(sp.expand(val))


def residual_without_factor(n: int = 6) -> sp.Expr:
    """What the root without 1/6 leaves: (n - 1) Delta/(4a)."""
    return polynomial_at_root(n, factor=1)


def check() -> dict[str, sp.Expr]:
    """Both signs with 1/6 give 0; without it 5 Delta/(4a)."""
    a, Delta = sp.symbols("a Delta", positive=True)
    out = {"with 1/6, sigma=+1": polynomial_at_root(6, sigma=1),
           "with 1/6, sigma=-1": polynomial_at_root(6, sigma=-1),
           "without 1/6": residual_without_factor(6)}
    assert out["with 1/6, sigma=+1"] == 0 and out["with 1/6, sigma=-1"] == 0
    assert sp.simplify(out["without 1/6"] - 5 * Delta / (4 * a)) == 0
    return out


if __name__ == "__main__":
    for k, v in check().items():
        print(f"{k}: {v}    LaTeX: {sp.latex(v)}")
