"""The layers stay true (docs/design.md section 7): in the core crate each layer imports only
the layers below it (physics, then law, then task, then control, then eval; error, parallel and
named_params serve all), and no two source files import each other, directly or through
others; in the Python package no library module imports the command line (gimbal_gym.cli),
and no modules import each other in a cycle.

The imports are read from the sources: ``use crate::...`` and ``crate::...`` paths in Rust
(comments and doc comments left out), ``import`` and ``from ... import`` statements
anywhere in a Python module (function-level imports included)."""

import ast
import re
from pathlib import Path

import pytest

from conftest import ROOT

CORE = ROOT / "crates" / "gimbal-core" / "src"
PACKAGE = ROOT / "python" / "gimbal_gym"

# The core's layers, bottom first; the modules at the root serve every layer.
LAYERS = ("physics", "law", "task", "control", "eval")
SHARED = {"error", "parallel", "named_params"}


# ---------------------------------------------------------------------------------------
# Rust


def rust_module(path: Path, root: Path) -> tuple[str, ...]:
    """The module path of a source file: src/physics/batch/mod.rs -> (physics, batch)."""
    parts = path.relative_to(root).with_suffix("").parts
    if parts[-1] in ("mod", "lib"):
        parts = parts[:-1]
    return parts


def rust_code(text: str) -> str:
    """The code of a Rust file without comments and without its `#[cfg(test)]` modules
    (tests may reach anything)."""
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    cut = re.search(r"#\[cfg\(test\)\]\s*mod\s+\w+\s*\{", text)
    return text[: cut.start()] if cut else text


def rust_imports(path: Path, modules: set[tuple[str, ...]], root: Path) -> set[tuple[str, ...]]:
    """The crate modules (files) that ``path`` names, from ``crate::a::b::...`` paths and
    ``use crate::{a::b, c}`` groups."""
    code = rust_code(path.read_text())
    found: set[tuple[str, ...]] = set()
    paths = re.findall(r"crate::((?:\w+::)*\w+)", code)
    for group in re.findall(r"crate::\{([^;]*)\}", code):
        paths += re.findall(r"(\w+(?:::\w+)*)", group)
    for p in paths:
        parts = tuple(p.split("::"))
        # The longest prefix that is a module file.
        for n in range(len(parts), 0, -1):
            if parts[:n] in modules:
                found.add(parts[:n])
                break
    found.discard(rust_module(path, root))
    return found


def rust_graph(root: Path = CORE) -> dict[tuple[str, ...], set[tuple[str, ...]]]:
    files = sorted(root.rglob("*.rs"))
    modules = {rust_module(f, root) for f in files}
    return {rust_module(f, root): rust_imports(f, modules, root) for f in files}


def layer(module: tuple[str, ...]) -> int | None:
    """The rank of a module's layer, or None for the shared root modules and the root."""
    if not module or module[0] in SHARED:
        return None
    return LAYERS.index(module[0])


def upward_imports(graph):
    return sorted(
        ("::".join(m), "::".join(d))
        for m, deps in graph.items()
        for d in deps
        if layer(m) is not None and layer(d) is not None and layer(d) > layer(m)
    )


def shared_imports(graph):
    """Imports of a layer by the shared root modules (which serve the layers)."""
    return sorted(
        ("::".join(m), "::".join(d))
        for m, deps in graph.items()
        for d in deps
        if m and m[0] in SHARED and layer(d) is not None
    )


def cycles(graph) -> list[list]:
    """The strongly connected components with more than one member (Tarjan)."""
    index: dict = {}
    low: dict = {}
    stack: list = []
    on_stack: set = set()
    found: list[list] = []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_core_layers_import_only_downward():
    graph = rust_graph()
    assert {m[0] for m in graph if m} >= set(LAYERS) | SHARED
    assert upward_imports(graph) == []
    assert shared_imports(graph) == []


def test_core_files_form_no_cycle():
    assert cycles(rust_graph()) == []


def test_bindings_files_form_no_cycle():
    assert cycles(rust_graph(ROOT / "crates" / "gimbal-py" / "src")) == []


def test_the_rust_check_catches_a_planted_upward_import(tmp_path):
    for f in CORE.rglob("*.rs"):
        target = tmp_path / f.relative_to(CORE)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(f.read_text())
    planted = tmp_path / "physics" / "friction.rs"
    planted.write_text("use crate::eval::metrics;\n" + planted.read_text())
    assert ("physics::friction", "eval::metrics") in upward_imports(rust_graph(tmp_path))


# ---------------------------------------------------------------------------------------
# Python


def python_module(path: Path, root: Path = PACKAGE) -> str:
    parts = ("gimbal_gym", *path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def python_imports(path: Path, modules: set[str], root: Path) -> set[str]:
    """The package's modules that ``path`` imports, anywhere in the file."""
    name = python_module(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            # `from a import b` imports the module a.b where b is one, else a.
            targets = [f"{base}.{a.name}" for a in node.names] + [base]
        else:
            continue
        for t in targets:
            while t and t not in modules:
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


def python_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    files = sorted(root.rglob("*.py"))
    modules = {python_module(f, root) for f in files} | {"gimbal_gym._core"}
    return {python_module(f, root): python_imports(f, modules, root) for f in files}


def module_cycles(graph) -> list[list]:
    """The cycles among modules. A package's __init__ imports its submodules by design,
    and a module that imports a package gets the names it re-exports: imports of a
    package are left out (the package's own imports still count)."""
    packages = {m for m in graph if any(d.startswith(f"{m}.") for d in graph)}
    return cycles({m: {d for d in deps if d not in packages} for m, deps in graph.items()})


def library_imports_of_cli(graph) -> list[tuple[str, str]]:
    return sorted(
        (m, d)
        for m, deps in graph.items()
        for d in deps
        if not m.startswith("gimbal_gym.cli") and d.startswith("gimbal_gym.cli")
    )


def test_library_never_imports_the_command_line():
    assert library_imports_of_cli(python_graph()) == []


def test_python_modules_form_no_cycle():
    assert module_cycles(python_graph()) == []


@pytest.mark.parametrize(
    ("planted", "line"),
    [
        ("metrics.py", "from gimbal_gym.cli import main"),
        ("tuning.py", "import gimbal_gym.cli"),
        ("experiments/train.py", "from gimbal_gym.cli._common import positive_int"),
    ],
)
def test_the_python_check_catches_a_planted_cli_import(tmp_path, planted, line):
    for f in PACKAGE.rglob("*.py"):
        target = tmp_path / f.relative_to(PACKAGE)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(f.read_text())
    path = tmp_path / planted
    path.write_text(f"{line}\n" + path.read_text())
    found = library_imports_of_cli(python_graph(tmp_path))
    planted_module = "gimbal_gym." + planted.removesuffix(".py").replace("/", ".")
    assert any(m == planted_module for m, _ in found)
