"""C test harness generated from the kernel list: call table and test vectors.

Every C test program of ours (the on-target test under QEMU, its host and sanitizer builds, the
libFuzzer target) reaches the kernels only through the table written here, built from
``derive.kernels.Builder``: a kernel added there is called, checked and fuzzed without touching
the C.  Each entry flattens a kernel's arguments into one input array and one output array, in
the order of the C signature.

The test vectors are the host check's own (``derive.verification``: same random workspace points,
inputs rounded to the precision, references from the model in mpmath, normwise scales, kappa,
expected status).  They are written per precision, since the reference is evaluated at the
rounded inputs.  The call table follows the generated header of the folder tested (``--c-dir``,
OUT/c), for any geometry.  Outputs go under build/ and are never committed.

    python tools/firmware/harness.py --out build/firmware/NAME [--geometry FILE] [--c-dir OUT/c] [--points N]

A kernel with an optional input (tool_ik's ref) gets a second entry that passes NULL for it
(``tool_ik_null_ref``); the whole machine's tool_fk, written in a template like dk_newton, gets
hand-written entries as dk_newton does.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from derive import geometry, verification
from derive import kernels as K
from derive.conventions.status import Status
from derive.kernels import dk_newton
from derive.model import parallel as model

ROOT = Path(__file__).resolve().parents[2]
OK, OUTSIDE, SINGULAR, INVALID, NOT_CONVERGED = tuple(Status)
# Statuses after which the C API promises that the outputs are untouched (see the header).
UNTOUCHED = (Status.SINGULAR, Status.INVALID_INPUT)
DEFAULT_POINTS = 96


def layout(k: K.Kernel):
    """Offsets of each argument in the flat input and output arrays."""
    ins, off = [], 0
    for a in k.inputs:
        ins.append((a, off))
        off += a.size
    n_in = off
    outs, off = [], 0
    for a in k.outputs:
        outs.append((a, off))
        off += a.size
    return ins, n_in, outs, off


def aliasing(k: K.Kernel):
    """Pair each output with the first unused input array of the same size: its offset in the
    flat input (or None), and per output element the flat input index it lands on (or -1)."""
    ins, _, outs, _ = layout(k)
    free = [(a, o) for a, o in ins if a.shape]
    targets, alias = [], []
    for a, _ in outs:
        match = next(((b, o) for b, o in free if b.size == a.size), None)
        if match:
            free.remove(match)
        targets.append(match[1] if match else None)
        alias += [match[1] + j for j in range(a.size)] if match else [-1] * a.size
    return targets, alias


@dataclass
class Entry:
    """One public function in the call table: its C wrappers and how its outputs behave."""

    name: str
    n_in: int
    n_out: int
    code: str  # h_call_<name> and h_call_aliased_<name>
    alias: list  # per output element: the input index it is written over, or -1
    untouched: tuple = UNTOUCHED  # statuses after which the guarded outputs are untouched
    n_guarded: int | None = None  # the leading outputs that promise holds for (default: all)


def null_entry_name(k: K.Kernel) -> str:
    """The entry that passes NULL for the kernel's optional inputs (tool_ik_null_ref)."""
    return f"{k.name}_null_" + "_".join(a.name for a in k.inputs if a.optional)


def kernel_entry(name: str, k: K.Kernel, null: bool = False) -> Entry:
    """One kernel's entry; ``null``: its optional inputs passed as NULL (and left out of ``in``)."""
    kept = K.Kernel(k.name, k.summary, k.equation, [a for a in k.inputs if not (null and a.optional)], k.outputs)
    ins, n_in, outs, n_out = layout(kept)
    place = {a.name: (f"in + {o}" if a.shape else f"in[{o}]") for a, o in ins}
    io_place = {a.name: (f"io + {o}" if a.shape else f"io[{o}]") for a, o in ins}
    args = [place.get(a.name, "NULL") for a in k.inputs] + [f"out + {o}" for _, o in outs]
    targets, alias = aliasing(kept)
    io_args = [io_place.get(a.name, "NULL") for a in k.inputs]
    out_args = [f"io + {t}" if t is not None else f"out + {o}" for (_, o), t in zip(outs, targets)]
    fn = null_entry_name(k) if null else k.name
    code = (
        f"static h_status h_call_{fn}(const h_real *in, h_real *out)\n"
        f"{{\n    return {name}_{k.name}({', '.join(args)});\n}}\n"
        f"static h_status h_call_aliased_{fn}(h_real *io, h_real *out)\n"
        f"{{\n    (void)out;\n    return {name}_{k.name}({', '.join(io_args + out_args)});\n}}"
    )
    written = set(k.written_on)  # tool_ik writes its outputs on SINGULAR
    return Entry(fn, n_in, n_out, code, alias, tuple(s for s in UNTOUCHED if s not in written))


DK_SEEDS = {"dk_newton": "in + 3", "dk_newton_default_seed": "0"}


def dk_newton_entries(name: str) -> list[Entry]:
    """dk_newton is an iteration written in a template (templates/c/dk_newton.c.j2), not a kernel
    of the list: two hand-written entries, with an explicit seed and with NULL (the workspace
    centre).  in = q[3], (p_seed[3],) max_iter, tol; out = p[3], iterations.  max_iter arrives as a
    real and is clamped to [-1, 64] before the conversion to int (converting an arbitrary real is
    undefined).  p is written only on OK and OUTSIDE_WORKSPACE; iterations on every return."""
    entries = []
    for fn, seed in DK_SEEDS.items():
        k = 3 if seed == "0" else 6

        def call(src: str, p: str, seed: str = seed, k: int = k) -> str:
            return (
                f"{name}_dk_newton({src}, {seed.replace('in', src)}, h_dk_iter({src}[{k}]), {src}[{k + 1}], {p}, &it)"
            )

        code = (
            f"static h_status h_call_{fn}(const h_real *in, h_real *out)\n"
            f"{{\n    int it = -7;\n    const h_status st = {call('in', 'out')};\n"
            f"    out[3] = (h_real)it;\n    return st;\n}}\n"
            f"static h_status h_call_aliased_{fn}(h_real *io, h_real *out)\n"
            f"{{\n    int it = -7;\n    const h_status st = {call('io', 'io')}; /* p over q */\n"
            f"    out[3] = (h_real)it;\n    return st;\n}}"
        )
        entries.append(Entry(fn, k + 2, 4, code, [0, 1, 2, -1], (SINGULAR, INVALID, NOT_CONVERGED), 3))
    return entries


TOOL_FK_SEEDS = {"tool_fk": "in + J", "tool_fk_default_seed": "NULL"}


def tool_fk_entries(name: str, joints: int) -> list[Entry]:
    """tool_fk (templates/c/tool_fk.c.j2: dk_newton, then tool_pose) by hand, as dk_newton: with an
    explicit seed and with NULL.  in = joints[N], (p_seed[3]); out = T[12], iterations.  T is
    written only on OK and OUTSIDE_WORKSPACE; iterations on every return.  T has no input of its
    size to alias: the aliased call writes it to out."""
    entries = []
    for fn, seed in TOOL_FK_SEEDS.items():
        seed = seed.replace("J", str(joints))
        n_in = joints + (0 if seed == "NULL" else 3)
        code = (
            f"static h_status h_call_{fn}(const h_real *in, h_real *out)\n"
            f"{{\n    int it = -7;\n    const h_status st = {name}_tool_fk(in, {seed}, out, &it);\n"
            f"    out[12] = (h_real)it;\n    return st;\n}}\n"
            f"static h_status h_call_aliased_{fn}(h_real *io, h_real *out)\n"
            f"{{\n    int it = -7;\n"
            f"    const h_status st = {name}_tool_fk(io, {seed.replace('in', 'io')}, out, &it);\n"
            f"    out[12] = (h_real)it;\n    return st;\n}}"
        )
        entries.append(Entry(fn, n_in, 13, code, [-1] * 13, (SINGULAR, INVALID, NOT_CONVERGED), 12))
    return entries


def entries(name: str, ks: list[K.Kernel], header_text: str = "") -> list[Entry]:
    """Every public function: the kernels of the list (and their NULL-input forms), then dk_newton
    and tool_fk when the header has them."""
    out = []
    for k in ks:
        out.append(kernel_entry(name, k))
        if any(a.optional for a in k.inputs):
            out.append(kernel_entry(name, k, null=True))
    if f"{name}_dk_newton(" in header_text and "dk_newton" not in {k.name for k in ks}:
        out += dk_newton_entries(name)
    if f"{name}_tool_fk(" in header_text:
        pose = next(k for k in ks if k.name == "tool_pose")
        out += tool_fk_entries(name, 3 + pose.inputs[1].size)
    return out


def calls_header(name: str, ks: list[K.Kernel], header_text: str = "") -> str:
    """The call table: one wrapper per public function, plus the status constants."""
    N = name.upper()
    es = entries(name, ks, header_text)
    lines = [
        "/* Generated by tools/firmware/harness.py from the kernel list: DO NOT EDIT. */",
        "#ifndef HARNESS_CALLS_H",
        "#define HARNESS_CALLS_H",
        f'#include "{name}.h"',
        "#include <stddef.h>",
        "",
        f"typedef {name}_real h_real;",
        f"typedef {name}_status h_status;",
    ]
    for s in Status:
        lines.append(f"#define H_{s.name} {N}_{s.name} /* {s.value} */")
    lines += [
        f"#define H_N_STATUS {len(Status)}",
        "",
        "typedef struct {",
        "    const char *name;",
        "    h_status (*call)(const h_real *in, h_real *out);",
        "    /* the same call with every output that can alias an input of its size (the header allows",
        "       it) written over that input in io; alias[j] is the io index of output element j, or -1",
        "       when it goes to out[j] */",
        "    h_status (*call_aliased)(h_real *io, h_real *out);",
        "    const signed char *alias;",
        "    const unsigned char *untouched; /* per status: 1 when the guarded outputs stay untouched */",
        "    unsigned n_in, n_out, n_guarded;",
        "} h_fn;",
        "",
        "static int h_dk_iter(h_real m)",
        "{",
        "    return m >= (h_real)64 ? 64 : (m >= (h_real)-1 ? (int)m : -1); /* NaN: -1 */",
        "}",
        "",
    ]
    for e in es:
        lines.append(e.code)
        lines.append(f"static const signed char h_alias_{e.name}[] = {{{', '.join(map(str, e.alias))}}};")
        lines.append(
            f"static const unsigned char h_untouched_{e.name}[H_N_STATUS] = {{"
            + ", ".join("1" if s in e.untouched else "0" for s in Status)
            + "};"
        )
    lines += ["", "static const h_fn h_fns[] = {"]
    for e in es:
        guarded = e.n_out if e.n_guarded is None else e.n_guarded
        lines.append(
            f'    {{"{e.name}", h_call_{e.name}, h_call_aliased_{e.name}, h_alias_{e.name}, '
            f"h_untouched_{e.name}, {e.n_in}u, {e.n_out}u, {guarded}u}},"
        )
    lines += [
        "};",
        f"#define H_N_FNS {len(es)}u",
        f"#define H_MAX_IN {max(e.n_in for e in es)}u",
        f"#define H_MAX_OUT {max(e.n_out for e in es)}u",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def _hex(v: float, suffix: str) -> str:
    return float(v).hex() + suffix


@dataclass
class Case:
    """One test vector: a call of entry ``fn`` and what a correct result is."""

    fn: int
    tag: str
    inputs: np.ndarray
    ref: np.ndarray
    scale: np.ndarray
    kappa: float
    status: int
    strict: bool


def cases(deriv, ks: list[K.Kernel], es: list[Entry], precision: str, n: int, seed: int = 20261213) -> list[Case]:
    """The host check's points for every kernel (derive/verification), and for dk_newton the leg
    lengths of those points' poses, to be solved back from the workspace centre (tool_fk: the
    joints of the poses, solved back to the tool pose).  A call that leaves an optional input out
    goes to the NULL entry; a point within rounding of one of tool_ik's choices is not a vector."""
    geo = deriv.geometry
    ref = verification.Reference(deriv.numeric, geo)
    inputs = verification.random_inputs(geo, n, seed)
    u = verification.UNIT_ROUNDOFF[precision]
    cast = np.float32 if precision == "float" else np.float64
    ik_q = verification.reference_ik_q(ref, inputs, cast)
    index = {e.name: i for i, e in enumerate(es)}
    out = []
    for k in ks:
        for i, args in enumerate(verification.point_calls(k, inputs, ik_q, cast)):
            want = verification.expected(ref, k, args, u)
            if not want.decided and want.status != Status.INVALID_INPUT:
                continue
            given = [a for a in k.inputs if args[a.name] is not None]
            fn = k.name if len(given) == len(k.inputs) else null_entry_name(k)
            flat_in = np.concatenate([np.ravel(np.asarray(args[a.name], dtype=np.float64)) for a in given])
            size = sum(a.size for a in k.outputs)
            refs = np.concatenate(want.refs) if want.refs else np.zeros(size)
            scales = np.concatenate(want.scales) if want.scales else np.ones(size)
            out.append(Case(index[fn], f"{fn}_{i}", flat_in, refs, scales, want.kappa, int(want.status), want.strict))
    for name in DK_SEEDS:
        if name in index:
            out += _dk_cases(ref, inputs, index[name], name, precision, cast)
    for name in TOOL_FK_SEEDS:
        if name in index:
            out += _tool_fk_cases(ref, inputs, index[name], name, precision, cast)
    return out


def _dk_cases(ref, inputs, fi, name, precision, cast) -> list[Case]:
    """q = q(p_true) rounded to the precision, solved from the workspace centre with the default
    bound and tolerance.  The pose is right when |p - p_true| <= ||J||_inf (tol + 2^7 u |q|): the
    tolerance met on q(p) as the kernels compute it, whose own error is within 2^7 u |q| (the
    verified bound of ik_p), mapped through J.  As a case: kappa 1, and the scale chosen so that
    err <= 2^7 u is that inequality.  The iteration count is not compared (scale 1e300)."""
    u = verification.UNIT_ROUNDOFF[precision]
    tol = 1e-3 if precision == "float" else 1e-9  # TRICEPT_DK_TOL, templates/c/dk_newton.h.j2
    centre = dk_newton.centre(ref.geo)
    out = []
    for i, p in enumerate(inputs["p"]):
        base = ref.base(("p", tuple(float(c) for c in p)))
        q = np.array([float(c) for c in base["q"]])
        q_in = q.astype(cast).astype(np.float64)
        J = base["J"]
        norm_j = max(sum(abs(float(J[r, c])) for c in range(3)) for r in range(3))
        bound = norm_j * (tol + verification.ERROR_GROWTH * u * float(np.max(q)))
        inside, margin = ref.inside(base["x"])
        seed_part = [] if name == "dk_newton_default_seed" else list(centre)
        flat_in = np.array([*q_in, *seed_part, float(dk_newton.MAX_ITER), tol])
        scale = np.array([bound / (verification.ERROR_GROWTH * u)] * 3 + [1e300])
        out.append(
            Case(
                fi,
                f"{name}_{i}",
                flat_in,
                np.array([*map(float, p), 0.0]),
                scale,
                1.0,
                (OK if inside else OUTSIDE),
                margin > 1e-4,
            )
        )
    return out


def _tool_fk_cases(ref, inputs, fi, name, precision, cast) -> list[Case]:
    """joints = (q(p_true), theta) rounded to the precision, solved back from the workspace centre.
    As for dk_newton: the pose is right when |T - T_true| <= ||J_tool||_inf (tol + 2^7 u |q|) plus
    tool_pose's own 2^7 u L, J_tool the tool Jacobian's leg columns; the scale is chosen so that
    err <= 2^7 u is that inequality.  The iteration count is not compared (scale 1e300)."""
    u = verification.UNIT_ROUNDOFF[precision]
    tol = 1e-3 if precision == "float" else 1e-9  # TRICEPT_DK_TOL, templates/c/dk_newton.h.j2
    mref = ref.tool
    centre = dk_newton.centre(ref.geo)
    out = []
    for i, (p, theta) in enumerate(zip(inputs["p"], inputs["theta"])):
        base = ref.base(("p", tuple(float(c) for c in p)))
        q = np.array([float(c) for c in base["q"]])
        th_in = np.asarray(theta, dtype=cast).astype(np.float64)
        T = np.array([float(c) for c in mref.tool_pose(p, th_in)])
        J, _ = mref.tool_jacobian(p, th_in)
        lever = max(sum(abs(float(J[r, c])) for c in range(3)) for r in range(6))
        L = float(np.max(np.abs(p))) + abs(float(mref.machine.h)) + float(np.max(np.abs(T[:3] - p)))
        bound = lever * (tol + verification.ERROR_GROWTH * u * float(np.max(q)))
        inside, margin = ref.inside(base["x"])
        fits = all(lo <= t <= hi for t, (lo, hi) in zip(th_in, (a.limits for a in ref.geo.wrist)))
        seed_part = [] if name == "tool_fk_default_seed" else list(centre)
        flat_in = np.array([*q.astype(cast).astype(np.float64), *th_in, *seed_part])
        scale = np.array(
            [(bound + verification.ERROR_GROWTH * u * L) / (verification.ERROR_GROWTH * u)] * 3
            + [(bound + verification.ERROR_GROWTH * u) / (verification.ERROR_GROWTH * u)] * 9
            + [1e300]
        )
        limit_margin = min(
            min(abs(t - lo), abs(hi - t)) for t, (lo, hi) in zip(th_in, (a.limits for a in ref.geo.wrist))
        )
        out.append(
            Case(
                fi,
                f"{name}_{i}",
                flat_in,
                np.array([*T, 0.0]),
                scale,
                1.0,
                (OK if inside and fits else OUTSIDE),
                margin > 1e-4 and limit_margin > 1e-4,
            )
        )
    return out


def vectors_header(all_cases: list[Case], precision: str, n: int, seed: int = 20261213) -> str:
    """Inputs, references, scales, kappa and expected status of every case, as C arrays."""
    u = verification.UNIT_ROUNDOFF[precision]
    suffix = "f" if precision == "float" else ""
    lines = [
        f"/* Generated by tools/firmware/harness.py ({precision}, {n} points per function, seed {seed}):"
        " DO NOT EDIT. */",
        "#ifndef HARNESS_VECTORS_H",
        "#define HARNESS_VECTORS_H",
        '#include "harness_calls.h"',
        "",
        f'#define H_PRECISION "{precision}"',
        f"#define H_UNIT_ROUNDOFF {u!r} /* u of {precision} */",
        f"#define H_ERROR_GROWTH {verification.ERROR_GROWTH!r} "
        "/* the bound on err / (u kappa), derive/verification.py */",
        f"#define H_POINTS {n}u",
        "",
        "typedef struct {",
        "    unsigned fn;                 /* index into h_fns */",
        "    unsigned char status;        /* expected status */",
        "    unsigned char strict;        /* the status must match (not within rounding of a bound) */",
        "    double kappa;",
        "    const h_real *in;",
        "    const double *ref, *scale;   /* per output element */",
        "} h_vector;",
        "",
    ]
    table = []
    for c in all_cases:
        lines.append(f"static const h_real in_{c.tag}[] = {{{', '.join(_hex(v, suffix) for v in c.inputs)}}};")
        lines.append(f"static const double ref_{c.tag}[] = {{{', '.join(_hex(v, '') for v in c.ref)}}};")
        lines.append(f"static const double sc_{c.tag}[] = {{{', '.join(_hex(v, '') for v in c.scale)}}};")
        table.append(
            f"    {{{c.fn}u, {c.status}u, {int(c.strict)}u, {_hex(c.kappa, '')}, in_{c.tag}, ref_{c.tag}, sc_{c.tag}}},"
        )
    lines += [
        "",
        "static const h_vector h_vectors[] = {",
        *table,
        "};",
        f"#define H_N_VECTORS {len(table)}u",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def seed_corpus(all_cases: list[Case], precision: str) -> dict[str, bytes]:
    """libFuzzer seeds: byte 0 the function's index, then its inputs' bit patterns (the test points)."""
    cast = np.float32 if precision == "float" else np.float64
    return {c.tag: bytes([c.fn]) + c.inputs.astype(cast).tobytes() for c in all_cases}


def workspace_values(deriv) -> list[float]:
    """Sizes of this geometry's own workspace: the bounds of r, alpha and beta (both signs of the
    angles), the centre pose p and its leg lengths q."""
    geo = deriv.geometry
    p = dk_newton.centre(geo)
    q = verification.Reference(deriv.numeric, geo).base(("p", tuple(float(c) for c in p)))["q"]
    angles = [*geo.alpha_range, *geo.beta_range]
    values = [*geo.r_range, *angles, *(-a for a in angles), *p, *(float(c) for c in q)]
    return list(dict.fromkeys(float(v) for v in values if math.isfinite(float(v))))


def fuzz_dictionary(precision: str, workspace: list[float]) -> str:
    """Bit patterns worth splicing in: NaN, infinities, zeros, subnormals, extremes, a time step,
    gains of both signs, and the sizes of the geometry's workspace (``workspace_values``)."""
    cast = np.float32 if precision == "float" else np.float64
    info = np.finfo(cast)
    values = [
        np.nan,
        np.inf,
        -np.inf,
        0.0,
        -0.0,
        info.smallest_subnormal,
        info.tiny,
        info.max,
        -info.max,
        info.eps,
        1.0,
        -1.0,
        1e-3,
        500.0,
        -500.0,
        *workspace,
    ]
    lines = [f"# special values and workspace sizes, {precision}"]
    for v in values:
        raw = np.array([v], dtype=cast).tobytes()
        lines.append('"' + "".join(f"\\x{b:02X}" for b in raw) + '"')
    return "\n".join(lines) + "\n"


def write(
    out: Path,
    geometry_file: Path = geometry.DEFAULT_GEOMETRY,
    points: int = DEFAULT_POINTS,
    precisions=("double", "float"),
    c_dir: Path = ROOT / "generated" / "c",
) -> dict:
    """Write harness_calls.h, vectors_<precision>.h, fuzz_<precision>.dict and the seed corpora
    seed_<precision>/ under ``out``, for the header <name>.h in ``c_dir``; returns {name: path}."""
    geo = geometry.load(geometry_file)
    deriv = model.derive(geo)
    ks = K.build(deriv)
    header = (Path(c_dir) / f"{geo.name}.h").read_text()
    es = entries(geo.name, ks, header)
    out.mkdir(parents=True, exist_ok=True)
    files = {"harness_calls.h": calls_header(geo.name, ks, header)}
    all_cases = {prec: cases(deriv, ks, es, prec, points) for prec in precisions}
    workspace = workspace_values(deriv)
    for prec in precisions:
        files[f"vectors_{prec}.h"] = vectors_header(all_cases[prec], prec, points)
        files[f"fuzz_{prec}.dict"] = fuzz_dictionary(prec, workspace)
    paths = {}
    for rel, text in files.items():
        path = out / rel
        path.write_text(text, encoding="utf-8")
        paths[rel] = path
    for prec in precisions:
        folder = out / f"seed_{prec}"
        shutil.rmtree(folder, ignore_errors=True)  # no seeds left from an earlier kernel list
        folder.mkdir()
        for stem, data in seed_corpus(all_cases[prec], prec).items():
            (folder / stem).write_bytes(data)
        paths[f"seed_{prec}"] = folder
    return paths


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Write the C harness (call table, test vectors) under OUT.")
    ap.add_argument("--out", type=Path, default=ROOT / "build" / "firmware" / "tricept", metavar="DIR")
    ap.add_argument("--geometry", type=Path, default=geometry.DEFAULT_GEOMETRY, metavar="FILE")
    ap.add_argument(
        "--c-dir",
        type=Path,
        default=ROOT / "generated" / "c",
        metavar="DIR",
        help="the generated C folder whose header the call table follows (OUT/c)",
    )
    ap.add_argument("--points", type=int, default=DEFAULT_POINTS, metavar="N", help="points per function")
    args = ap.parse_args(argv)
    for path in write(args.out, args.geometry, args.points, c_dir=args.c_dir).values():
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
