"""The docs pages: the index, their links, no development history, and every measured number they
quote held to what the software computes now (tests/docs_facts.py explains the markers).

The numbers that are cheap to compute are compared here, from the committed generated/ folder
and in-process computations; a number that only an expensive run knows is compared by the test
that makes that run (tests/test_*.py, some of them in the thorough tier).  Every marker must be
named by some test, and every name a test uses must be a marker.
"""
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from derive import analysis, geometry, paper, simulate, table1
from tests import docs_facts
from tests.conftest import GENERATED, SKEWED

ROOT = docs_facts.ROOT
DOCS = docs_facts.DOCS
HISTORY = re.compile(r"this branch|that branch|issue [0-9]+|other engineers|before the merge|after the merge"
                     r"|we tried|the review", re.IGNORECASE)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def _prose(path: Path) -> str:
    return "\n".join(line for _, line in docs_facts._outside_code(path.read_text(encoding="utf-8")))


# --- the pages ------------------------------------------------------------------------------------

def test_the_index_lists_every_page_and_every_listed_page_exists():
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    listed = [m.group(1) for m in re.finditer(r"^- \[[^\]]+\]\(([^)]+\.md)\):", index, re.M)]
    assert listed and len(listed) == len(set(listed))
    for page in listed:
        assert (DOCS / page).is_file(), f"docs/README.md lists {page}, which does not exist"
    pages = {p.name for p in DOCS.glob("*.md")} - {"README.md"}
    assert pages <= set(listed), f"docs/README.md does not list {sorted(pages - set(listed))}: add one line each"


def _anchors(path: Path) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown page."""
    heads = [line.lstrip("#").strip() for _, line in docs_facts._outside_code(path.read_text(encoding="utf-8"))
             if line.startswith("#")]
    return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize("page", [*sorted(p.name for p in DOCS.glob("*.md")), "../README.md"])
def test_every_relative_link_resolves(page):
    """A relative link names a file that exists; into a Markdown page, its #anchor a heading there."""
    path = (DOCS / page).resolve()
    broken = []
    for target in LINK.findall(_prose(path)):
        if re.match(r"^[a-z]+:", target):
            continue
        file, _, anchor = target.partition("#")
        dest = path.parent / file if file else path
        if not dest.exists() or (anchor and dest.suffix == ".md" and anchor not in _anchors(dest)):
            broken.append(target)
    assert not broken, f"docs/{page}: links to missing files or headings: {broken}"


_PAGES = [pytest.param(p, id=str(p.relative_to(ROOT))) for p in sorted(DOCS.glob("*.md"))]
_PAGES.append(pytest.param(ROOT / "README.md", id="README.md"))


def test_the_readme_stays_short_and_gives_the_two_setup_commands():
    """The README is the ten-minute introduction: detail lives in docs/."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 300
    assert "make regenerate" in text and "make test" in text and "docs/README.md" in text


@pytest.mark.parametrize("path", _PAGES)
def test_no_development_history(path):
    text = path.read_text(encoding="utf-8")
    found = sorted({m.group(0) for m in HISTORY.finditer(text)})
    assert not found, f"{path.relative_to(ROOT)} tells the story of its making: {found}"


def test_every_marker_is_checked_by_a_test_and_every_checked_name_is_a_marker():
    facts, tables, markers = docs_facts.parsed()
    named = {name for _, name, _ in markers}
    unparsed = [(n, w) for kind, n, w in markers if kind == "fact" and n not in facts]
    assert not unparsed, f"fact markers not right after a number or [list]: {unparsed}"
    unchecked = sorted(named - docs_facts.referenced())
    assert not unchecked, (f"markers that no test compares with the software: "
                           f"{[(n, docs_facts.where(n)) for n in unchecked]}")
    missing = sorted(docs_facts.referenced() - named)
    assert not missing, f"tests name facts or tables that no page has: {missing}"


def test_repeated_facts_and_tables_read_the_same_everywhere():
    facts, tables, _ = docs_facts.parsed()
    for name in facts:
        docs_facts.fact(name)
    for name in tables:
        docs_facts.table(name)


def test_the_fact_parser():
    text = ("a 36<!-- fact: t.a --> b [1.5, -2]<!-- fact: t.b --> c 2.9e-09<!-- fact: t.c --> "
            "d 893,101<!-- fact: t.d -->")
    assert [m.groups() for m in docs_facts.FACT.finditer(text)] == [
        ("36", "t.a"), ("[1.5, -2]", "t.b"), ("2.9e-09", "t.c"), ("893,101", "t.d")]
    assert docs_facts.render([0.0, -0.0001, 1.25], ".3f") == "[0.000, 0.000, 1.250]"
    assert docs_facts._cells(r"| a \| b | c |") == [r"a \| b", "c"]


# --- the paper and its errata, from the committed REPORT.md ----------------------------------------

def _report():
    return (GENERATED / "REPORT.md").read_text(encoding="utf-8")


def test_paper_counts_are_the_reports():
    m = re.search(r"\*\*(\d+) printed entries: (\d+) consistent, (\d+) inconsistent, (\d+) unreadable\.\*\*", _report())
    total, ok, bad, unreadable = map(int, m.groups())
    docs_facts.check("paper.entries", total, "d")
    docs_facts.check("paper.consistent", ok, "d")
    docs_facts.check("paper.inconsistent", bad, "d")
    docs_facts.check("paper.unreadable", unreadable, "d")


def test_errata_of_the_equations_are_the_reports():
    text = _report()
    eq3 = re.search(r"Eq\. \(3\), entry \(1, 3\): inconsistent\..*?printed ([\d.]+), derived ([\d.]+)\.", text, re.S)
    docs_facts.check("errata.eq3.printed", eq3.group(1))
    docs_facts.check("errata.eq3.derived", eq3.group(2))
    eq10 = re.search(r"Eq\. \(10\), entry \(3, 1\): inconsistent\..*?printed 382\.5, derived ([\d.]+)\. "
                     r"The printed value is attained at .*?r = ([\d.]+)\.", text, re.S)
    docs_facts.check("errata.eq10.derived", eq10.group(1))
    docs_facts.check("errata.eq10.printed_r", eq10.group(2))
    assert "Eq. (6), entry (2, 3): unreadable." in text


def test_identities_are_the_checks(hp1_generated, hp1):
    """The identity table names what the check runs: the symbolic ones of REPORT.md and the
    numerical ones, by name and method (neither depends on the points evaluated)."""
    from derive.verification import identities as numeric

    rows = [list(r) for r in re.findall(r"^\| (.+?) \| pass \| (symbolic zero test) \|$", _report(), re.M)]
    model = hp1_generated.derivation.numeric
    rows += [[i.name, i.method] for i in numeric.numeric_identities(model, hp1) + numeric.casadi_identities(model, hp1)]
    docs_facts.check_table("identities", rows, ["identity", "method"])


def _roundings(expr, env) -> int:
    """Roundings along the longest dependency chain of an expression, counted pessimistically:
    a sum or product of k terms as k - 1 roundings in a row, whatever order the printer takes."""
    import sympy as sp

    if expr.is_Symbol:
        return env.get(expr, 0)
    if expr.is_Number:
        return 0
    deepest = max((_roundings(a, env) for a in expr.args), default=0)
    if isinstance(expr, (sp.Add, sp.Mul)):
        return deepest + len(expr.args) - 1
    if isinstance(expr, sp.Pow) and expr.exp.is_Integer and abs(expr.exp) > 1:
        return deepest + abs(int(expr.exp))        # x**n as repeated products, at worst
    return deepest + 1                              # sqrt, a reciprocal, a function call


def test_error_bound_chain_lengths(hp1_generated):
    """derivation.md's justification of 2^7: the longest chain of roundings of each kernel."""
    from derive import lowering
    from derive.kernels import Let

    chain = {}
    for k in hp1_generated.kernels:
        low, env = lowering.lower(k), {}
        for st in low.statements:
            if isinstance(st, Let):
                env[st.sym] = _roundings(st.expr, env)
        chain[k.name] = max(_roundings(e, env) for _, _, e in low.stores)
    longest = max(n for name, n in chain.items() if name != "manipulability")
    assert 2 * longest < 2**7
    docs_facts.check("kernels.max_chain", longest, "d")
    docs_facts.check("kernels.manipulability_chain", chain["manipulability"], "d")


def test_op_counts_are_the_manifests():
    functions = json.loads((GENERATED / "manifest.json").read_text())["functions"]
    order = [r[0].strip("`") for r in docs_facts.table("ops").rows]
    assert set(order) == set(functions)
    docs_facts.check_table("ops", [[f"`{fn}`", *(functions[fn][k] for k in ("add", "mul", "div", "sqrt", "sin", "cos",
                                                                            "atan2"))] for fn in order])


# --- Table I and the mapping onto another robot ------------------------------------------------------

def test_table1_is_what_the_kernels_compute(py_kernels, hp1):
    rows = table1.compute(py_kernels, hp1)

    def printed(row, name):
        cell = row["cells"][name]
        note = {"agrees": "", "last digit": " (last digit)"}.get(cell["verdict"], " (disagrees)")
        text = f"{cell['printed']}{note}"
        return f"**{text}**" if cell["verdict"] not in ("agrees", "last digit") else text

    docs_facts.check_table("table1", [[docs_facts.render(r["p"], "g"), docs_facts.render(r["u"], "g"),
                                       f"{r['nu']:.5f}", printed(r, "nu"), f"{r['phi']:.5f}", printed(r, "phi")]
                                      for r in rows])
    agree = sum(r["cells"][n]["verdict"] == "agrees" for r in rows for n in ("nu", "phi"))
    docs_facts.check("table1.agree", agree, "d")
    docs_facts.check("table1.row6.phi3", rows[5]["phi"], ".3f")
    corner = np.array(paper.TABLE1[3]["p"])
    docs_facts.check("workspace.corner_tilt_deg", math.degrees(math.acos(corner[2] / np.linalg.norm(corner))), ".1f")


def test_table1_row6_readings_that_do_not_give_the_printed_phi(py_kernels, hp1):
    rows = table1.compute(py_kernels, hp1)
    alt = {k: v[1] for k, v in table1._alternatives(py_kernels, 5, rows).items()}
    assert all(f"{v:.3f}" != "1.633" for v in alt.values())
    docs_facts.check("table1.row6.exact_pose", next(v for k, v in alt.items() if k.startswith("the exact pose")), ".5f")
    docs_facts.check("table1.row6.radial_u", alt["u exactly along p (p/|p|)"], ".5f")
    unnormalised = next(v for k, v in alt.items() if k.startswith("u as printed"))
    docs_facts.check("table1.row6.unnormalised_u", unnormalised, ".5f")


def test_table1_mapped_onto_the_skewed_geometry():
    skewed = geometry.load(SKEWED)
    x = [paper.map_x(skewed, paper.x_of(row["p"])) for row in paper.TABLE1]
    cells = [[f"{xi[0]:.0f}", f"{math.degrees(xi[1]):.0f}", f"{math.degrees(xi[2]):.0f}"] for xi in x]
    assert cells[0] == cells[1] and cells[3] == cells[4] == cells[5]
    docs_facts.check_table("table1.mapped", [["1, 2", *cells[0]], ["3", *cells[2]], ["4, 5, 6", *cells[3]]])


def test_figure_records_of_the_skewed_geometry():
    rec = analysis.figure_records(geometry.load(SKEWED))
    docs_facts.check("figures.skewed.fig5_r", rec["fig5_determinants.png"]["r_mm"][0], "g")
    docs_facts.check("figures.skewed.fig5_z", rec["fig5_determinants.png"]["z_mm"][0], ".1f")
    p1, p2 = rec["fig6_ellipses.png"]["p_mm"]
    docs_facts.check("figures.skewed.fig6_p1", p1, ".1f")
    docs_facts.check("figures.skewed.fig6_p2", p2, ".1f")
    assert rec["map_manipulability.png"]["r_mm"] == rec["map_ratios.png"]["r_mm"]
    docs_facts.check("figures.skewed.map_r", rec["map_ratios.png"]["r_mm"], "g")


# --- the case study's printed inputs -----------------------------------------------------------------

def test_case_study_errata(py_kernels):
    traj = simulate.case_study(simulate.sample_times(simulate.CASE_DT, simulate.CASE_T_END))
    (k, step), = simulate.jumps(traj)
    assert traj.t[k] == simulate.CASE_SWITCH
    docs_facts.check("errata.case.jump", step, "g")
    # q_d(t) = q0 + (q1 - q0)(3 s^2 - 2 s^3), s = t / T: t^3 coefficient -2 dq / T^3, t^2 3 dq / T^2
    T, q0 = simulate.CASE_SWITCH, simulate.CASE_CUBICS[:, 3]
    exact = []
    for i in range(3):
        dq = simulate.CASE_HOLD[i] - q0[i]
        exact.append([-2 * dq / T**3, 3 * dq / T**2])
        c3, c2 = simulate.CASE_CUBICS[i, :2]         # printed: integers near these, zero velocity at T
        assert c2 == -3 * c3 and c3 == round(c3) and abs(c3 - exact[i][0]) < 1
        assert simulate.CASE_HOLD[i] - (q0[i] + c3 * T**3 + c2 * T**2) == -4 * (exact[i][0] - c3)
    docs_facts.check("errata.case.cubic1", exact[0], "g")
    docs_facts.check("errata.case.cubic2", exact[1], "g")
    docs_facts.check("errata.case.cubic3", exact[2], "g")
    p, _, status = py_kernels.dk_newton(np.full(3, 1500.0), return_status=True)
    assert status == 0 and p[0] == p[1] == 0
    docs_facts.check("errata.case.p0_exact", p[2], ".5f")
    p, _, status = py_kernels.dk_newton(simulate.CASE_HOLD, return_status=True)
    x = py_kernels.x_of_p(p)
    assert status == 1            # OUTSIDE_WORKSPACE
    docs_facts.check("errata.case.alpha_end", math.degrees(x[1]), ".2f")
    docs_facts.check("errata.case.beta_end", math.degrees(x[2]), ".2f")


def test_case_end_pose():
    """Where the printed cubics end (simulate.CASE_END_X; test_direct_kinematics checks it)."""
    docs_facts.check("cldk.end_alpha_deg", math.degrees(simulate.CASE_END_X[1]), ".2f")
    docs_facts.check("cldk.end_beta_deg", math.degrees(simulate.CASE_END_X[2]), ".2f")


def test_mapped_case_study_poses():
    """On another robot the case study runs between the printed start and end poses mapped into its
    box (the kernels are not needed for the poses themselves)."""
    skewed = geometry.load(SKEWED)
    docs_facts.check("mapped.p_start", paper.map_pose(skewed, simulate.CASE_P0), ".3f")
    docs_facts.check("mapped.p_end", paper.p_of(paper.map_x(skewed, simulate.CASE_END_X)), ".3f")


# --- firmware numbers that are constants of the tests -------------------------------------------------

def test_misra_advisory_table_is_the_asserted_set():
    """The counts are the set tests/test_firmware.py asserts on cppcheck's output."""
    from tests.test_firmware import MISRA_ADVISORY, _module

    rows = docs_facts.table("misra.advisory").rows
    assert {r[0].split()[0]: int(r[1]) for r in rows} == MISRA_ADVISORY
    cats = list(_module("firmware").MISRA_CATEGORY.values())
    docs_facts.check("misra.rules", len(cats), "d")
    docs_facts.check("misra.mandatory", cats.count("mandatory"), "d")
    docs_facts.check("misra.required", cats.count("required"), "d")
    docs_facts.check("misra.advisory", cats.count("advisory"), "d")


# --- the shell commands the pages show (tests/docs_facts.py: the block markers) ----------------------

COMMAND = re.compile(r"^(?:sudo |\$ )?(?:make|python3?|\.venv/bin/python|cd|g\+\+|gcc|halcompile|linuxcnc)(?:\s|$)")
INLINE = re.compile(r"`((?:python -m derive|make) [^`]+)`")


def _blocks():
    return [(page, b) for page in docs_facts.pages() for b in docs_facts.blocks(page)]


def test_every_shell_block_says_what_runs_it():
    """A shell block carries a marker; a block that shows commands is labelled sh."""
    unmarked = [b.where for _, b in _blocks()
                if b.lang in docs_facts.SHELL and b.kind not in ("run", "thorough", "synopsis", "not run")]
    assert not unmarked, f"shell blocks without <!-- run -->, <!-- run: thorough -->, <!-- synopsis --> or " \
                         f"<!-- not run: REASON --> on the line before the fence: {unmarked}"
    unlabelled = [b.where for _, b in _blocks() if not b.lang and any(COMMAND.match(c) for c in
                                                                      docs_facts.commands(b.text))]
    assert not unlabelled, f"blocks of commands not fenced as ```sh: {unlabelled}"
    stray = [b.where for _, b in _blocks() if b.kind == "file" and b.lang in docs_facts.SHELL]
    assert not stray, f"<!-- file: --> before a shell block (mark it run instead): {stray}"


def _subcommands() -> dict:
    import argparse

    from derive import cli

    action = next(a for a in cli.parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {o for a in sub._actions for o in a.option_strings} for name, sub in action.choices.items()}


def _make_names() -> tuple[set, set]:
    """The Makefile's targets and the variables it reads."""
    text = (ROOT / "Makefile").read_text(encoding="utf-8")
    targets = {t for line in re.findall(r"^([\w][\w .-]*?)\s*:(?!=)", text, re.M) for t in line.split()}
    return targets, set(re.findall(r"\$\((\w+)\)", text))


def _unknown_names(command: str, options: dict, targets: set, variables: set) -> list[str]:
    """What a `python -m derive ...` or `make ...` command names that does not exist."""
    words = command.split()
    if words[:3] == ["python", "-m", "derive"]:
        if len(words) < 4 or words[3].isupper():          # python -m derive COMMAND: a placeholder
            return []
        if words[3] not in options:
            return [f"command {' '.join(words[3:4]) or '(none)'}"]
        named = re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", command)
        return [o for o in named if o not in options[words[3]] | {"--help"}]
    if words[0] == "make":
        bad = []
        for w in words[1:]:
            name = re.match(r"\[?([A-Za-z_][\w-]*)(=?)", w)
            if name and name.group(2) and name.group(1) not in variables:
                bad.append(f"variable {name.group(1)}")
            elif name and not name.group(2) and w == name.group(1) and name.group(1) not in targets:
                bad.append(f"target {w}")
        return bad
    return []


def test_synopses_and_quoted_commands_name_what_exists():
    """Every command, --option, make target and make variable of a synopsis block or of a command
    quoted in the prose exists (a renamed option leaves no page behind)."""
    options, (targets, variables) = _subcommands(), _make_names()
    shown = [(b.where, c) for _, b in _blocks() if b.kind == "synopsis" for c in docs_facts.commands(b.text)]
    for page in docs_facts.pages():
        numbered = list(docs_facts._outside_code(page.read_text(encoding="utf-8")))
        prose = "\n".join(line for _, line in numbered)            # a quoted command may span two lines
        for m in INLINE.finditer(prose):
            n = numbered[prose.count("\n", 0, m.start())][0]
            shown.append((f"{page.relative_to(ROOT)}:{n}", " ".join(m.group(1).split())))
    assert len(shown) > 40
    bad = [(where, c, u) for where, c in shown if (u := _unknown_names(c, options, targets, variables))]
    assert not bad, "commands in the docs that name what does not exist:\n" + "\n".join(map(str, bad))


def _fresh_copy(tmp_path: Path) -> Path:
    """The repository's files (no .git, build/, caches) in a temporary folder, with a .venv that
    is this interpreter's, so that `make` and `python` there run the copy's code and never write
    into the repository."""
    import shutil
    import sys

    def skipped(folder, names):
        top = Path(folder) == ROOT
        return [n for n in names if n in ("__pycache__", ".pytest_cache", ".ruff_cache") or n.endswith(".egg-info")
                or (top and n in (".git", ".venv", "build"))]

    copy = tmp_path / "repo"
    shutil.copytree(ROOT, copy, ignore=skipped, symlinks=True)
    venv, prefix = copy / ".venv", Path(sys.prefix)
    (venv / "bin").mkdir(parents=True)
    for name in ("pyvenv.cfg",):
        if (prefix / name).is_file():
            shutil.copy(prefix / name, venv / name)
    for name in ("lib", "lib64"):
        if (prefix / name).exists():
            (venv / name).symlink_to(prefix / name)
    for name in ("python", "python3"):
        (venv / "bin" / name).symlink_to(sys.executable)
    (venv / ".installed").touch()            # newer than pyproject.toml: make never rebuilds it
    return copy


def _runs():
    pages = {}
    for page, b in _blocks():
        pages.setdefault(page, []).append(b)
    for page, bs in pages.items():
        kinds = {b.kind for b in bs}
        rel = str(page.relative_to(ROOT))
        if "run" in kinds:
            yield pytest.param(page, ("run",), id=rel)
        if "thorough" in kinds:
            yield pytest.param(page, ("run", "thorough"), id=f"{rel}-thorough", marks=pytest.mark.thorough)


@pytest.mark.parametrize("page, kinds", list(_runs()))
def test_the_shown_commands_run(tmp_path, page, kinds):
    """The page's blocks marked run (and, in the thorough tier, run: thorough), in page order, each
    in its own shell from the top of a fresh copy of the repository: exit status 0."""
    import os
    import subprocess

    copy = _fresh_copy(tmp_path)
    bs = docs_facts.blocks(page)
    for b in bs:
        if b.kind == "file":
            (copy / b.path).write_text(b.text, encoding="utf-8")
    env = {**os.environ, "PATH": f"{copy / '.venv' / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}",
           "PYTHONPATH": str(copy)}
    before = _stamps()
    for b in (b for b in bs if b.kind in kinds):
        res = subprocess.run(["bash", "-euo", "pipefail", "-c", b.text], cwd=copy, env=env, capture_output=True,
                             text=True, timeout=3600)
        assert res.returncode == 0, (f"{b.where}: exit status {res.returncode}\n{b.text}\n"
                                     f"{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    assert _stamps() == before, "a command of the page wrote into the repository, not into its copy"


def _stamps() -> dict:
    """Size and modification time of each file of what the pages' commands write (generated/,
    docs/) in the repository itself."""
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for folder in (ROOT / "generated", DOCS)
            for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
