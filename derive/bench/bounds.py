"""The lower bound beside each row: what the arithmetic a kernel cannot avoid costs on this CPU.

A micro-benchmark (templates/bench/ops.c.j2), run in the same session as the timings, measures
the throughput of independent double additions, multiplications, divisions and square roots,
and the latency of dependent chains of each.  For a kernel whose object (ours without the
checks, at the same flags) holds n_div divisions, n_sqrt square roots and n_flop other
floating-point instructions (an fma is one):

    divider bound  = n_div * t_div + n_sqrt * t_sqrt       (one divide/sqrt unit: they queue)
    flop bound     = n_flop * t_flop                       (t_flop: a mix of adds and multiplies)
    lower bound    = max(divider bound, flop bound)

The max, not the sum: the mix of 4 independent divisions with 8 additions per iteration takes
the time of the 4 divisions alone (measured in the same run, ``mix_div_add`` against ``mix_div``),
so the adders run beside the divider.  No code of those operations can run faster on this CPU,
so no call of the kernel can, whatever its formulation of the same operations; calls back to back
(as the harness makes them) can overlap, so the bound is a throughput bound.

The critical path (an estimate, shown beside it) is the longest chain of dependent operations in
the lowered kernel, each at its measured latency: what one isolated call takes at least, which
back-to-back calls can hide by overlapping.
"""

from __future__ import annotations

import json
import statistics
import subprocess
from pathlib import Path

import sympy as sp

from . import harness
from . import pipeline_access as pa

STREAMS, ITERATIONS = 8, 400_000


def run_ops(folder: Path, flags: str, passes: int) -> dict:
    """{test: median ns} and every pass, from the micro-benchmark built with ``flags``."""
    folder.mkdir(parents=True, exist_ok=True)
    src = folder / "ops.c"
    src.write_text(harness.environment().get_template("ops.c.j2").render(streams=STREAMS, iterations=ITERATIONS))
    tag = flags.replace(" ", "").replace("-", "_").strip("_")
    exe = folder / f"ops_{tag}"
    cmd = [
        "gcc",
        *harness.C_FLAGS,
        *harness.COMMON_FLAGS,
        *harness.FLAG_SETS[flags],
        "-fno-tree-vectorize",
        "-fno-math-errno",
        "-D_POSIX_C_SOURCE=199309L",
        str(src),
        "-o",
        str(exe),
        "-lm",
    ]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr}")
    raw = json.loads(subprocess.run([str(exe), str(passes)], capture_output=True, text=True, check=True).stdout)
    raw.pop("sink")
    return {"ns": {k: statistics.median(v) for k, v in raw.items()}, "all": raw}


def bound(counts: dict, ops: dict) -> dict:
    """The lower bound of a kernel from its object's counts (objcount) and the measured ns."""
    t = ops["ns"]
    n_div, n_sqrt = counts.get("div", 0), counts.get("sqrt", 0)
    n_flop = counts.get("add", 0) + counts.get("mul", 0) - counts.get("fma", 0)
    divider = n_div * t["thr_div"] + n_sqrt * t["thr_sqrt"]
    flops = n_flop * t["thr_addmul"]
    return {
        "ns": max(divider, flops),
        "divider_ns": divider,
        "flop_ns": flops,
        "n_div": n_div,
        "n_sqrt": n_sqrt,
        "n_flop": n_flop,
    }


def critical_path(low, ops: dict) -> float:
    """Longest chain of dependent operations of a lowered kernel (Let statements and stores), ns,
    with each operation at its measured latency; sums and products are evaluated left to right,
    as the C printer writes them."""
    lat = ops["ns"]
    add, mul, div, root = lat["lat_add"], lat["lat_mul"], lat["lat_div"], lat["lat_sqrt"]
    ready: dict = {}

    def cost(e) -> float:
        if e.is_Atom:
            return ready.get(e, 0.0)
        if e.is_Add:
            return _fold([cost(a) for a in e.args], add)
        if e.is_Mul:
            num = [a for a in e.args if not (a.is_Pow and a.exp.is_negative)]
            den = [1 / a for a in e.args if a.is_Pow and a.exp.is_negative]
            t = _fold([cost(a) for a in num if a != -1], mul)
            if den:
                t = max(t, _fold([cost(a) for a in den], mul)) + div
            return t
        if e.is_Pow:
            base, n = cost(e.base), e.exp
            if n.is_Integer:
                k = abs(int(n))
                return base + (k - 1) * mul + (div if n < 0 else 0.0)
            return base + root + (div if n < 0 else 0.0)
        if isinstance(e, sp.Piecewise):
            return max(cost(a) for a in e.args[0][:1] + e.args[1][:1]) + add
        return max((cost(a) for a in e.args), default=0.0)

    for st in low.statements:
        if isinstance(st, pa.Let):
            ready[st.sym] = cost(st.expr)
    return max((cost(e) for _, _, e in low.stores), default=0.0)


def _fold(times: list, step: float) -> float:
    if not times:
        return 0.0
    t = times[0]
    for x in times[1:]:
        t = max(t, x) + step
    return t
