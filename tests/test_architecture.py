"""The import graph of crashviz: no cycles, no imports inside functions (except the optional heavy
dependencies and the CLI's command modules) and no import against the layers.

The layer table is the one drawn in docs/architecture.md; keep the two the same.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "crashviz"

# Layer of each package (longest matching prefix): the folders are the layers. An import may go to
# the same package or a lower layer, never a higher one, and never sideways to another package
# of its own layer.
LAYERS: dict[str, int] = {
    "crashviz": 0,  # the package face (version) and the entry point below
    "crashviz.core": 0,  # units, errors, file formats, the parameter schema, package resources
    "crashviz.library": 0,  # package data: the case library (no code)
    "crashviz.model": 1,  # the physics of one moment: vehicle, impact, contact rule, injury
    "crashviz.sim": 2,  # forward simulation: motion, brake, sensor, TTC, systems, run-out, batch
    "crashviz.case": 3,  # the case: schema and loading, case tools, the library generator
    "crashviz.analysis": 4,  # studies, reconstruction, validation, reports, the kernels' compile
    "crashviz.io": 4,  # OpenSCENARIO and OpenDRIVE
    "crashviz.app": 5,  # the viser app
    "crashviz.benchmarks": 6,  # crashviz bench (times the app too)
    "crashviz.assets": 6,  # package data, and the car-mesh generator (uses the app's mesh code)
    "crashviz.cli": 7,  # the command line
    "crashviz.__main__": 8,  # python -m crashviz: runs the CLI
}

# Imports allowed inside functions: optional or heavy third-party packages that only some paths
# need (the study's cluster and progress bar, the report's figures, the app's server and meshes,
# the browser tests' driver), so that `import crashviz.<x>` stays light.
LAZY_OK = {
    "dask",
    "distributed",
    "matplotlib",
    "scipy",
    "viser",
    "playwright",
    "trimesh",
    "pyarrow",
    "tqdm",
    "xmlschema",  # the XSD validation of OpenSCENARIO files only (a test-extra dependency)
}
# The CLI builds its parser by importing every command module (importlib), so a command module
# imports what its command needs inside run(); that keeps `crashviz --help` fast.
LAZY_MODULES = ("crashviz.cli.commands",)
# Function-level imports of crashviz modules still waiting to move to module level: none.
PENDING: set[tuple[str, str]] = set()


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.Module, module: str, is_pkg: bool):
    """(target, lineno, in_function) of every import that runs (not under TYPE_CHECKING)."""
    out: list[tuple[str, int, bool, list[str]]] = []

    def visit(node: ast.AST, in_fn: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit(sub, in_fn)
                continue
            fn = in_fn or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                out.extend((a.name, child.lineno, in_fn, []) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = module.split(".") if is_pkg else module.split(".")[:-1]
                    base = base[: len(base) - child.level + 1]
                    target = ".".join([*base, child.module] if child.module else base)
                else:
                    target = child.module or ""
                out.append((target, child.lineno, in_fn, [a.name for a in child.names]))
            visit(child, fn)

    visit(tree, False)
    return out


def import_graph(root: Path = PACKAGE):
    """{module: [(target module, lineno, in_function)]} over crashviz's own modules, plus the
    function-level imports of third-party modules."""
    files = {_module_name(f, root): f for f in sorted(root.rglob("*.py"))}
    graph: dict[str, list[tuple[str, int, bool]]] = {}
    for mod, f in files.items():
        edges = []
        for target, line, in_fn, names in _imports(
            ast.parse(f.read_text(encoding="utf-8")), mod, f.name == "__init__.py"
        ):
            subs = [f"{target}.{n}" for n in names if f"{target}.{n}" in files]
            for t in subs or [target]:
                edges.append((t, line, in_fn))
                # importing a.b.c runs the package a.b first (unless it is the importer's own)
                parts = t.split(".")
                for k in range(2, len(parts)):
                    pkg = ".".join(parts[:k])
                    if pkg in files and not (mod == pkg or mod.startswith(pkg + ".")):
                        edges.append((pkg, line, in_fn))
        graph[mod] = edges
    return graph, files


def _layer(module: str) -> int | None:
    best = None
    for prefix, layer in LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, layer)
    return None if best is None else best[1]


def _package(module: str) -> str:
    """The layer-table entry ``module`` belongs to."""
    return max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)


def _in(module: str, group: tuple[str, ...]) -> bool:
    return any(module == g or module.startswith(g + ".") for g in group)


def find_cycles(graph) -> list[list[str]]:
    """One cycle per strongly connected component of the crashviz-internal graph."""
    nodes = set(graph)
    adj = {m: sorted({t for t, _, _ in graph[m] if t in nodes and t != m}) for m in graph}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    sccs: list[list[str]] = []
    counter = [0]

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adj[v]:
            if w not in index:
                strong(w)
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
                sccs.append(comp)

    for v in sorted(adj):
        if v not in index:
            strong(v)

    cycles = []
    for comp in sccs:  # a path back to the start inside the component, for the message
        members = set(comp)
        start = min(comp)
        path, seen = [start], {start}
        while True:
            nxt = [w for w in adj[path[-1]] if w in members]
            back = [w for w in nxt if w == start]
            if back and len(path) > 1:
                break
            fresh = [w for w in nxt if w not in seen]
            if not fresh:
                break
            path.append(fresh[0])
            seen.add(fresh[0])
        cycles.append([*path, start])
    return cycles


def cycle_problems(root: Path = PACKAGE) -> list[str]:
    graph, _ = import_graph(root)
    return [" -> ".join(c) for c in find_cycles(graph)]


def local_import_problems(root: Path = PACKAGE) -> list[str]:
    graph, files = import_graph(root)
    out = []
    for mod, edges in graph.items():
        if _in(mod, LAZY_MODULES):
            continue
        for target, line, in_fn in edges:
            if not in_fn or target.split(".")[0] in LAZY_OK:
                continue
            if (mod, target) in PENDING or (mod, target.rsplit(".", 1)[0]) in PENDING:
                continue
            out.append(
                f"{files[mod].relative_to(root.parent)}:{line}: import of {target} inside a function"
            )
    return out


def layer_problems(root: Path = PACKAGE) -> list[str]:
    graph, files = import_graph(root)
    out = []
    for mod, edges in graph.items():
        lm = _layer(mod)
        assert lm is not None, f"{mod}: not in the layer table (tests/test_architecture.py)"
        for target, line, _ in edges:
            if not target.startswith("crashviz"):
                continue
            lt = _layer(target)
            where = f"{files[mod].relative_to(root.parent)}:{line}"
            if lt is None:
                out.append(f"{where}: {target} is not in the layer table")
            elif lt > lm:
                out.append(f"{where}: {mod} (layer {lm}) imports {target} (layer {lt})")
            elif lt == lm and _package(mod) != _package(target) and lm > 0:
                out.append(f"{where}: {mod} imports {target}, a sibling package of its layer")
    return out


def test_no_import_cycles():
    assert cycle_problems() == []


def test_no_imports_inside_functions():
    assert local_import_problems() == []


def test_imports_follow_the_layers():
    assert layer_problems() == []


def test_the_docs_draw_the_same_layer_table():
    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    for prefix, layer in LAYERS.items():
        assert f"| {layer} | `{prefix}` |" in doc, prefix


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_import_problems(root: Path = PACKAGE) -> list[str]:
    """Every place a crashviz module takes another module's private (``_``-prefixed) name: a
    ``from crashviz.x import _name``, or ``x._name`` on a crashviz module imported as ``x``."""
    files = {_module_name(f, root): f for f in sorted(root.rglob("*.py"))}
    out = []
    for mod, f in files.items():
        tree = ast.parse(f.read_text(encoding="utf-8"))
        aliases: dict[str, str] = {}  # local name -> crashviz module it is bound to
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                target = node.module or ""
                if node.level:
                    base = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
                    base = base[: len(base) - node.level + 1]
                    target = ".".join([*base, node.module] if node.module else base)
                if not target.startswith("crashviz") or target == mod:
                    continue
                for a in node.names:
                    if f"{target}.{a.name}" in files:
                        aliases[a.asname or a.name] = f"{target}.{a.name}"
                    elif _private(a.name):
                        out.append(
                            f"{f.relative_to(root.parent)}:{node.lineno}: {mod} imports {a.name} from {target}"
                        )
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("crashviz") and a.asname:
                        aliases[a.asname] = a.name
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and aliases[node.value.id] != mod
                and _private(node.attr)
            ):
                out.append(
                    f"{f.relative_to(root.parent)}:{node.lineno}: {mod} reads {node.attr} of "
                    f"{aliases[node.value.id]}"
                )
    return out


def test_no_module_takes_another_modules_private_names():
    assert private_import_problems() == []


def test_the_private_name_check_sees_both_forms(tmp_path):
    pkg = tmp_path / "crashviz"
    (pkg / "sim").mkdir(parents=True)
    for name in ("__init__.py", "sim/__init__.py", "sim/a.py"):
        (pkg / name).write_text("_hidden = 1\n", encoding="utf-8")
    (pkg / "sim" / "b.py").write_text(
        "from crashviz.sim.a import _hidden\nfrom crashviz.sim import a\nx = a._hidden\n",
        encoding="utf-8",
    )
    problems = private_import_problems(pkg)
    assert (
        len(problems) == 2 and "imports _hidden" in problems[0] and "reads _hidden" in problems[1]
    )
