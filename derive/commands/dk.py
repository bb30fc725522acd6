"""python -m derive dk: every real direct-kinematics solution for given leg lengths."""
from __future__ import annotations

import json
import math

from .. import ranges
from ..errors import EXIT_OK, UsageError
from .common import geometry_option, numbers

NAME = "dk"


def parser(sub):
    p = sub.add_parser(
        NAME, help="every real direct-kinematics solution for given leg lengths (complete, by elimination)",
        description="Every real solution (r of either sign, alpha and beta over the whole circle, both branches of "
                    "the universal joint) of q(x) = Q, found by eliminating r and beta from the derived equations "
                    "down to one polynomial in tan(alpha'/2), isolating all its real roots exactly, and polishing "
                    "each candidate with Newton.  Exit 0 on success, 2 bad input.")
    geometry_option(p)
    p.add_argument("--q", required=True, metavar="Q1,Q2,Q3",
                   help="joint values (mm): the leg lengths, or with a [legs] offset the encoder readings")
    p.add_argument("--json", action="store_true",
                   help='print {"count": n, "solutions": [{"p", "x", "in_workspace", "residual"}]}')
    return p


def reachable(geo, q) -> None:
    """UsageError unless the legs l_i = q_i + o_i could belong to a pose: each a length in the range
    of derive.ranges (which bounds the exact elimination's work), and assemblable
    (derive.geometry.assembly_problem: no pose, in or out of the workspace, has other legs)."""
    from ..geometry import assembly_problem

    legs = [v + o for v, o in zip(q, geo.leg_offsets)]
    what = "leg" if not any(geo.leg_offsets) else "leg q_i + o_i"
    for i, leg in enumerate(legs):
        ranges.check(leg, "length", f"--q: {what} {i + 1}")
    problem = assembly_problem(geo, legs)
    if problem is not None:
        raise UsageError(f"--q: {problem}")


def run(args, geo) -> int:
    q = numbers(args.q, "--q", 3, what="leg lengths in mm")
    if not all(v + o > 0 for v, o in zip(q, geo.leg_offsets)):
        what = "leg lengths > 0 mm" if not any(geo.leg_offsets) else "readings whose legs q_i + o_i are > 0 mm"
        raise UsageError(f"--q: expected three finite {what}, got {args.q!r}")
    reachable(geo, q)
    from .. import allsolutions

    result = allsolutions.solve(geo, q)
    if args.json:
        print(json.dumps({"count": len(result.solutions), "solutions": [s.as_json() for s in result.solutions]},
                         indent=2))
        return EXIT_OK
    c = result.counts()
    print(f"q = {list(q)} mm: {c['real']} real solutions; {c['r_positive']} with r > 0, "
          f"{c['physical_branch']} on the physical branch (cos beta > 0), "
          f"{c['r_positive_and_physical_branch']} with both, {c['in_workspace']} inside the workspace")
    spur = sum(d * m for d, m, _n, s in result.factors if s)
    print(f"elimination: resultant in tan(alpha'/2) of degree {result.resultant_degree} (Bezout bound "
          f"{result.bezout}); spurious factors (r undetermined, or 1 + t^2) of total degree {spur}; eliminant "
          f"degree {result.eliminant_degree}: at most {result.eliminant_degree} complex solutions, "
          f"{sum(n for _d, _m, n, s in result.factors if not s)} real roots")
    for s in result.solutions:
        r, al, be = s.x
        print(f"  p = [{s.p[0]:11.4f}, {s.p[1]:11.4f}, {s.p[2]:11.4f}] mm   r = {r:10.4f} mm, "
              f"alpha = {math.degrees(al):9.4f} deg, beta = {math.degrees(be):9.4f} deg   "
              f"{'in workspace' if s.in_workspace else '            '}  residual {s.residual:.1e} mm")
    return EXIT_OK
