"""The measured numbers of the docs, named, so that tests hold them to what the software computes.

In a Markdown page (docs/*.md or README.md) a number that is a measured fact is followed, with
nothing between, by an HTML comment that names it; a bracketed list counts as one fact:

    36<!-- fact: paper.consistent --> of the 39<!-- fact: paper.entries --> entries
    p at 4 s is [434.526, 866.622, 242.561]<!-- fact: cldk.inverse.p_4s --> mm

and a table of measured values is preceded by a comment line that names it:

    <!-- table: ops -->
    | function | add | mul | ...

A name may appear more than once (one fact quoted on two pages); every occurrence must then
read the same.  A test compares a fact or a table with what the software computes now:

    docs_facts.check("paper.consistent", n_consistent, "d")
    docs_facts.check_table("ops", rows)          # rows: lists of cell texts, header excluded

Names are written literally in the tests (``docs_facts.check("name", ...)``): tests/test_docs.py
finds them there and fails on a marker that no test names.

The shell commands of a page are held to the software the same way.  Every fenced block of shell
(```sh) is preceded, on the line right before its fence, by a comment that says what a test does
with it:

    <!-- run -->               tests/test_docs.py runs it (the default tier: seconds)
    <!-- run: thorough -->     tests/test_docs.py runs it in the thorough tier (minutes)
    <!-- synopsis -->          a usage line with [optional] parts: every command, make target,
                               make variable and --option it names must exist
    <!-- not run: REASON -->   nothing runs it, for the reason given (root, a real machine, ...)

The blocks a test runs run in page order, each in its own shell from the top of a fresh copy of
the repository in a temporary folder (the thorough run of a page runs its quick blocks too, so a
block may use what an earlier one wrote).  A block of another language preceded by
``<!-- file: PATH -->`` is written to PATH in that copy first (a listing the commands compile).
A command quoted in the prose (`python -m derive ...`, `make ...`) is checked as a synopsis is.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"

NAME = r"[A-Za-z0-9_.\-]+"
NUMBER = r"[-+]?\d[\d,]*(?:\.\d+)?(?:e[-+]?\d+)?"
FACT = re.compile(rf"(\[[^\[\]\n]*\]|{NUMBER})<!-- fact: ({NAME}) -->")
MARKER = re.compile(rf"<!-- (fact|table): ({NAME}) -->")
TABLE = re.compile(rf"^<!-- table: ({NAME}) -->\s*$")
# the comment before a fenced block; the fences that hold shell commands
BLOCK_MARKER = re.compile(r"^<!-- (run|run: thorough|synopsis|not run: .*\S.*|file: \S+) -->\s*$")
SHELL = ("sh", "bash", "shell", "console")
# how the tests name facts and tables: a literal first argument
REFERENCE = re.compile(rf"docs_facts\.(?:check|check_table|fact|table)\(\s*[\"']({NAME})[\"']")


def pages() -> list[Path]:
    """Every page that may hold facts: docs/*.md and the top-level README."""
    return sorted(DOCS.glob("*.md")) + [ROOT / "README.md"]


@dataclass(frozen=True)
class Table:
    header: list
    rows: list
    where: str


def _cells(line: str) -> list[str]:
    """The cells of a Markdown table row; an escaped \\| stays inside its cell."""
    inner = line.strip()
    inner = inner[1:] if inner.startswith("|") else inner
    inner = inner[:-1] if inner.endswith("|") and not inner.endswith("\\|") else inner
    return [c.strip() for c in re.split(r"(?<!\\)\|", inner)]


def _outside_code(text: str):
    """(line number, line) of the lines outside fenced code blocks."""
    fenced = False
    for n, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if not fenced:
            yield n, line


@lru_cache(maxsize=None)
def _parse(paths: tuple) -> tuple[dict, dict, list]:
    """(facts: name -> [(text, where)], tables: name -> [Table], markers: [(kind, name, where)])."""
    facts, tables, markers = {}, {}, []
    for path in map(Path, paths):
        text = path.read_text(encoding="utf-8")
        lines = list(_outside_code(text))
        for i, (n, line) in enumerate(lines):
            where = f"{path.relative_to(ROOT)}:{n}"
            markers += [(m.group(1), m.group(2), where) for m in MARKER.finditer(line)]
            for m in FACT.finditer(line):
                facts.setdefault(m.group(2), []).append((m.group(1), where))
            t = TABLE.match(line)
            if t:
                body = []
                for _n, row in lines[i + 1:]:
                    if not row.strip() and not body:
                        continue
                    if not row.lstrip().startswith("|"):
                        break
                    body.append(_cells(row))
                if len(body) < 2:
                    raise ValueError(f"{where}: <!-- table: {t.group(1)} --> is not followed by a table")
                tables.setdefault(t.group(1), []).append(Table(body[0], body[2:], where))
    return facts, tables, markers


def parsed():
    return _parse(tuple(str(p) for p in pages()))


def fact(name: str) -> str:
    """The text of the fact ``name`` (the same at every occurrence)."""
    facts = parsed()[0]
    if name not in facts:
        raise KeyError(f"no <!-- fact: {name} --> after a number in docs/*.md or README.md")
    texts = {t for t, _ in facts[name]}
    if len(texts) > 1:
        raise AssertionError(f"fact {name} reads differently where it is quoted: {facts[name]}")
    return facts[name][0][0]


def where(name: str) -> str:
    facts, tables, _ = parsed()
    found = [w for _, w in facts.get(name, [])] + [t.where for t in tables.get(name, [])]
    return ", ".join(found) or "nowhere"


def table(name: str) -> Table:
    tables = parsed()[1]
    if name not in tables:
        raise KeyError(f"no <!-- table: {name} --> before a table in docs/*.md or README.md")
    first = tables[name][0]
    for other in tables[name][1:]:
        if other.rows != first.rows:
            raise AssertionError(f"table {name} reads differently at {first.where} and {other.where}")
    return first


def render(value, fmt: str) -> str:
    """A value as the docs write it: format(value, fmt), a sequence as [a, b, c]."""
    if isinstance(value, str):
        return value
    if hasattr(value, "__len__"):
        return "[" + ", ".join(render(v, fmt) for v in value) + "]"
    text = format(value, fmt)
    if text.startswith("-") and float(text.replace(",", "")) == 0:
        text = text[1:]          # -0.000 reads 0.000
    return text


# A computed float that lies within its last bits of a rounding boundary of the docs' digits rounds
# the other way on another CPU or BLAS kernel (results of a solve differ there by ~1e-10 relatively
# at most): the docs' number is then accepted when it is the value rounded to its digits within a
# millionth of their last unit.
BOUNDARY_SLACK = 1e-6


def _last_unit(text: str) -> float:
    """The unit of the last digit of a number as the docs write it (123.45 -> 0.01, 1.5e-05 -> 1e-06)."""
    mantissa, _, exponent = text.replace(",", "").lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def _rounds_to(value, text: str) -> bool:
    values = list(value) if hasattr(value, "__len__") else [value]
    texts = re.findall(NUMBER, text)
    if len(values) != len(texts) or not all(isinstance(v, float) for v in values):
        return False
    return all(abs(v - float(t.replace(",", ""))) <= 0.5 * _last_unit(t) * (1 + BOUNDARY_SLACK)
               for v, t in zip(values, texts))


def check(name: str, value, fmt: str = "g") -> None:
    """The fact reads as ``value`` rendered with ``fmt`` (a float: or as the value rounded to the
    docs' digits, when it lies at a rounding boundary, see BOUNDARY_SLACK)."""
    want, got = render(value, fmt), fact(name)
    assert got == want or _rounds_to(value, got), \
        f"docs fact {name} ({where(name)}) reads {got}; the software gives {want}"


def check_table(name: str, rows: list, header: list | None = None) -> None:
    """The table's rows (and header, if given) are these, cell by cell."""
    t = table(name)
    rows = [[str(c) for c in r] for r in rows]
    if header is not None:
        assert t.header == list(header), f"docs table {name} ({t.where}): header {t.header}, expected {header}"
    diff = [f"  docs:     | {' | '.join(a)} |\n  computed: | {' | '.join(b)} |"
            for a, b in zip(t.rows, rows) if a != b]
    assert len(t.rows) == len(rows) and not diff, (
        f"docs table {name} ({t.where}) differs from what the software computes "
        f"({len(t.rows)} rows in the docs, {len(rows)} computed):\n" + "\n".join(diff))


def referenced() -> set[str]:
    """Every fact and table name that a test under tests/ names literally."""
    names = set()
    for path in (ROOT / "tests").rglob("*.py"):
        if path.resolve() != Path(__file__).resolve():          # not the examples above
            names |= set(REFERENCE.findall(path.read_text(encoding="utf-8")))
    return names


# --- the fenced blocks and the commands they show -------------------------------------------------

@dataclass(frozen=True)
class Block:
    lang: str
    marker: str | None        # the comment's text on the line before the fence ("run", "not run: ...")
    text: str
    where: str

    @property
    def kind(self) -> str | None:
        """run, thorough, synopsis, not run, file or None (no marker)."""
        if self.marker is None:
            return None
        head = self.marker.split(":")[0]
        return "thorough" if self.marker == "run: thorough" else head

    @property
    def path(self) -> str:
        """The file a ``file:`` block is written to."""
        return self.marker.split(":", 1)[1].strip()


def blocks(path: Path) -> list[Block]:
    """Every fenced block of the page, with the marker (if any) on the line before its fence."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    found, i = [], 0
    while i < len(lines):
        fence = lines[i].strip()
        if fence.startswith("```"):
            end = next((j for j in range(i + 1, len(lines)) if lines[j].strip().startswith("```")), len(lines))
            m = BLOCK_MARKER.match(lines[i - 1].strip()) if i else None
            found.append(Block(fence[3:].strip(), m.group(1) if m else None, "\n".join(lines[i + 1:end]) + "\n",
                               f"{Path(path).resolve().relative_to(ROOT)}:{i + 1}"))
            i = end
        i += 1
    return found


def commands(text: str) -> list[str]:
    """The commands of a shell text: a backslash or an indented line continues the one above;
    comments are dropped."""
    out = []
    for line in text.replace("\\\n", " ").splitlines():
        code = re.sub(r"(^|\s)#.*$", "", line).rstrip()
        if not code.strip():
            continue
        if line[:1].isspace() and out:
            out[-1] += " " + code.strip()
        else:
            out.append(code.strip())
    return out
