"""Op-count budget: divisions, square roots and libm calls per generated function may not grow.

The counts are those of the lowered IR of a fresh generation (manifest.json "functions",
computed by derive.lowering), so the test is deterministic and times nothing.  Budgets live in
tests/op_budget.json, one per function name: the default geometry's functions, and the whole
machine's (tool_pose, tool_ik, tool_jacobian) over the shipped wrists, the narrow-limits wrist and
the rigid tool (the budget of a name is the most any of them needs).  `make bench` measures what
the counts cost.
"""

import json
from pathlib import Path

import pytest

BUDGET_FILE = Path(__file__).with_name("op_budget.json")
COUNTED = ("div", "sqrt", "libm")
NOT_LIBM = ("add", "mul", "div", "sqrt")


def _budgets():
    return {k: v for k, v in json.loads(BUDGET_FILE.read_text()).items() if not k.startswith("_")}


def _counts(ops: dict) -> dict:
    return {
        "div": ops.get("div", 0),
        "sqrt": ops.get("sqrt", 0),
        "libm": sum(n for op, n in ops.items() if op not in NOT_LIBM),
    }


@pytest.fixture(scope="module", params=["default", "wrist", "ac", "limited", "rigid"])
def functions(request, hp1_generated):
    gen = hp1_generated if request.param == "default" else request.getfixturevalue("tool_built")[request.param].gen
    return json.loads(gen.files["manifest.json"])["functions"]


def test_every_function_has_a_budget(functions):
    missing = sorted(set(functions) - set(_budgets()))
    assert not missing, f"no op budget for {missing}: record their div/sqrt/libm counts in {BUDGET_FILE.name}"


def test_counts_within_budget(functions):
    budgets = _budgets()
    over = []
    for fn, ops in sorted(functions.items()):
        got, allowed = _counts(ops), budgets.get(fn)
        if allowed is None:
            continue
        over += [f"{fn}: {op} {got[op]} > budget {allowed[op]}" for op in COUNTED if got[op] > allowed[op]]
    assert not over, "op counts grew past the budget in tests/op_budget.json:\n  " + "\n  ".join(over)


def test_tool_ik_libm_is_one_atan2_per_wrist_angle_per_branch(tool_built):
    """tool_ik: atan2 once per wrist angle on the plus branch, on the minus branch's angles that
    do not mirror the plus branch's (derive.machine.mirror) and on the singular branch's computed
    angles, sin and cos once (of ref's theta_1, the singular branch's); the rigid form none.
    tool_pose and tool_jacobian: sin and cos of the wrist angles they need, nothing else."""
    from derive.machine.model import Machine

    for key, b in tool_built.items():
        ops = json.loads(b.gen.files["manifest.json"])["functions"]
        n = b.nm.n
        mirrored = len(Machine(b.geo).mirrors) if n else 0
        assert ops["tool_ik"]["atan2"] == (3 * n - 1 - mirrored if n else 0), key
        assert ops["tool_ik"]["sin"] == ops["tool_ik"]["cos"] == (1 if n else 0), key
        assert ops["tool_pose"]["sin"] == ops["tool_pose"]["cos"] == n and ops["tool_pose"]["atan2"] == 0, key


def test_budget_counts_what_the_printer_emits():
    """The counter behind the manifest sees a division in 1/x, a square root and a libm call."""
    import sympy as sp

    from derive.kernels.ops import count_ops

    x, y = sp.symbols("x y", positive=True)
    c = count_ops(1 / sp.sqrt(x) + sp.sin(y) / x)
    assert _counts(dict(c)) == {"div": 2, "sqrt": 1, "libm": 1}
