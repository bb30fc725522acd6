"""The lowering's deferral of finiteness tests (derive.lowering.defer_finiteness): a test leaves the
common path only for inputs whose NaN or inf provably reaches a checked output, and a later check
with another status tests it first."""

import sympy as sp

from derive import lowering
from derive.conventions.status import Status
from derive.kernels import Arg, Cond, Kernel, Require, finite

X, Y, Z = sp.symbols("x y z", real=True)


def _kernel(output, extra_check: bool = False) -> Kernel:
    k = Kernel("probe", "a probe", "-", [Arg("u", (X, Y, Z), "u")])
    k.require(finite(X, Y, Z), Status.INVALID_INPUT, "u must be finite", deferrable=True)
    if extra_check:
        k.require([Cond(X - 1, ">")], Status.SINGULAR, "x must exceed 1")
    k.output("o", [output], "o", shape=())
    return k


def _requires(k: Kernel) -> list:
    return [st for st in lowering.lower(k).statements if isinstance(st, Require)]


def test_sums_products_and_square_roots_carry_a_non_finite_input_to_the_output():
    checks = _requires(_kernel(sp.sqrt(X**2 + 1) * Y - 3 * Z))
    assert len(checks) == 1  # only the outputs' test: it finds x, y and z
    assert "a NaN or inf in u makes an output non-finite" in checks[0].why


def test_a_denominator_or_a_selection_keeps_the_test_in_place():
    expr = X + 1 / Y + sp.Piecewise((1, Z > 0), (2, True))
    checks = _requires(_kernel(expr))
    in_place = [st for st in checks if st.why == "u must be finite"]
    assert len(in_place) == 1 and {c.lhs for c in in_place[0].conds} == {Y, Z}
    assert not in_place[0].deferrable


def test_a_later_check_with_another_status_tests_the_deferred_inputs_first():
    checks = _requires(_kernel(X * Y * Z, extra_check=True))
    singular = next(st for st in checks if st.status == Status.SINGULAR)
    assert {c.lhs for c in singular.first} == {X, Y, Z} and singular.first_why == "u must be finite"


def test_an_output_another_tested_output_carries_is_not_tested_itself():
    k = Kernel("probe", "a probe", "-", [Arg("u", (X, Y, Z), "u")])
    v = k.let("v", 1 / X)  # a division: v can be inf for a finite x
    k.output("v", [v], "v", shape=())
    k.output("w", [Y + 2 * v], "w", shape=())  # a NaN or inf of v makes w one
    k.output("z", [1 / Z], "z", shape=())  # carried by no other output
    final = _requires(k)[-1]
    tested = {str(c.lhs) for c in final.conds}
    assert tested == {"out_w0", "out_z0"}, tested
