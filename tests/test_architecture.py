"""The house: no import loops in derive/ (at module level or inside functions), the pipeline's
dependencies point one way, and a backend is one module plus its template folder."""

import ast
import json
from pathlib import Path

from tests.conftest import GENERATED, ROOT

PACKAGE = ROOT / "derive"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    """{module: modules of derive it imports}, from every import statement anywhere in the file."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                # 'from X import m' depends on the module X.m when there is one, else on X
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            else:
                continue
            for t in targets:
                while t and t not in modules:
                    t = t.rpartition(".")[0]
                if t and t != name and t.startswith("derive"):
                    deps.add(t)
        graph[name] = deps
    return graph


def cycles(graph) -> list[list[str]]:
    """Every strongly connected component with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_loops_in_derive():
    found = cycles(import_graph())
    assert not found, "import loops in derive/: " + "; ".join(" <-> ".join(c) for c in found)


TOY_BACKEND = '''"""A toy backend: one text file listing each kernel's name and its operation counts."""
from pathlib import Path

from derive.backends.common import environment

NAME = "toy"


def render(ctx):
    env = environment(Path(__file__).parent / "templates")
    return {"toy/kernels.txt": env.get_template("toy/kernels.txt.j2").render(**ctx.template_context())}
'''
TOY_TEMPLATE = "{% for k in kernels %}{{ name }}_{{ k.name }} {{ k.ops.div }} {{ k.ops.sqrt }}\n{% endfor %}"


def test_a_backend_is_one_module_and_its_template_folder(tmp_path, monkeypatch, hp1):
    """Adding a backend touches only its module and its templates: dropped beside the others (here
    in a folder added to the package's search path), it is found and rendered by the pipeline."""
    from derive import backends, pipeline

    (tmp_path / "toy.py").write_text(TOY_BACKEND)
    (tmp_path / "templates" / "toy").mkdir(parents=True)
    (tmp_path / "templates" / "toy" / "kernels.txt.j2").write_text(TOY_TEMPLATE)
    monkeypatch.setattr(backends, "__path__", [*backends.__path__, str(tmp_path)])
    assert "toy" in [b.NAME for b in backends.discover()]
    gen = pipeline.generate(hp1)
    lines = gen.files["toy/kernels.txt"].splitlines()
    assert lines[0].startswith("tricept_p_of_x ") and len(lines) == len(gen.kernels)
    assert "toy/kernels.txt" in json.loads(gen.files["manifest.json"])["files"]
    for rel in ("c/tricept.c", "c/tricept.h", "python/tricept.py"):  # the other backends unchanged
        assert gen.files[rel].encode() == (GENERATED / rel).read_bytes(), rel


def test_every_backend_has_a_name_a_renderer_and_its_templates():
    from derive import backends
    from derive.backends.common import TEMPLATES

    for b in backends.discover():
        assert isinstance(b.NAME, str) and callable(b.render), b.__name__
        if b.NAME != "casadi":  # CasADi serialises functions: no templates
            assert (TEMPLATES / b.NAME).is_dir(), b.NAME


# --- the allowed dependencies between the package's units (tools/architecture.py) ----------------


def _units_graph() -> dict[str, dict[str, list[str]]]:
    from tools.architecture import unit_of

    out: dict[str, dict[str, list[str]]] = {}
    for mod, deps in import_graph().items():
        for dep in deps:
            a, b = unit_of(mod), unit_of(dep)
            if a != b:
                out.setdefault(a, {}).setdefault(b, []).append(f"{mod} -> {dep}")
    return out


def test_every_unit_of_the_package_is_in_the_dependency_table():
    from tools.architecture import ALLOWED

    units = {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"} | {"derive"}
    units |= {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").exists()}
    assert units - set(ALLOWED) == set(), "units missing from tools/architecture.py"
    assert set(ALLOWED) - units == set(), "units in tools/architecture.py that do not exist"


def test_imports_between_units_are_the_allowed_ones():
    from tools.architecture import ALLOWED

    bad = [
        edge
        for a, targets in _units_graph().items()
        for b, edges in targets.items()
        if b not in ALLOWED[a]
        for edge in edges
    ]
    assert not bad, "imports the dependency table does not allow: " + "; ".join(bad)


def test_the_allowed_dependencies_point_one_way():
    from tools.architecture import ALLOWED

    assert cycles(ALLOWED) == []


def test_the_top_level_holds_at_most_ten_modules():
    top = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(top) <= 10, top


def test_docs_architecture_is_drawn_from_the_table():
    from tools.architecture import PAGE, page_with_table

    text = PAGE.read_text()
    assert page_with_table(text) == text, "docs/architecture.md is stale: python tools/architecture.py --write"


def test_no_private_name_crosses_a_module_boundary():
    """No ``from x import _name`` and no ``module._name`` of another module of the package."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    found = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("derive")):
                for a in node.names:
                    if a.name.startswith("_") and not a.name.startswith("__"):
                        found.append(f"{name}: imports {a.name}")
                    aliases.add(a.asname or a.name)
            elif isinstance(node, ast.Import):
                aliases |= {a.asname or a.name.split(".")[0] for a in node.names if a.name.startswith("derive")}
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                found.append(f"{name}: {node.value.id}.{node.attr}")
    assert not found, "; ".join(found)


def test_every_tolerance_has_one_home():
    """Each tolerance of derive/conventions/tolerances.py is given a value there and nowhere else: no Python
    module assigns it a number, no template writes a number for its macro or constant."""
    import re

    from derive.conventions import tolerances

    names = set(tolerances.KERNEL["double"]) | {n for n in vars(tolerances) if n.isupper() and n != "KERNEL"}
    names |= {n.removeprefix("GEOMETRY_") for n in names if n.startswith("GEOMETRY_")}
    names |= {"DIGITS", "JINV_SINGULAR_TOL"}
    number = r"[-+(]*\s*(?:[A-Z_]+_R\()?[0-9.]+(?:e[-+]?[0-9]+)?"
    found = []
    for path in [*PACKAGE.rglob("*.py"), *(ROOT / "templates").rglob("*.j2")]:
        if path.name == "tolerances.py":
            continue
        text = path.read_text(encoding="utf-8")
        for name in sorted(names):
            if re.search(rf"^\s*{name}\s*(?::[^=]+)?=\s*{number}", text, re.M) or re.search(
                rf"#define\s+\S*{name}\s+{number}", text
            ):
                found.append(f"{path.relative_to(ROOT)}: {name}")
    assert not found, "tolerances given a value outside derive/conventions/tolerances.py: " + "; ".join(found)
