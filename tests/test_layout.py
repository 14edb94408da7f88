"""The package layout's promises: ``import modi`` loads no GL, no import cycles, no private names
imported from another package, and every package is listed in pyproject.toml."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import tomllib

import modi

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("modi", "explorer")


def module_files() -> dict[str, Path]:
    """Dotted module name -> file, for every module of modi/ and explorer/."""
    out = {}
    for top in PACKAGES:
        for f in sorted((REPO / top).rglob("*.py")):
            parts = list(f.relative_to(REPO).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> list[tuple[str, str | None]]:
    """(imported module, imported name or None) for every import statement, at any depth (lazy
    imports inside functions count: they are dependencies too)."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in modules:
                    out.append((sub, None))
                elif base == "modi" and a.name in modi._EXPORTS:
                    out.append((modi._EXPORTS[a.name], a.name))  # the lazy public API: its defining module
                else:
                    out.append((base, a.name))
    return out


def private_attributes_of_modules(path: Path, modules: dict[str, Path]) -> list[str]:
    """``alias._name`` uses where ``alias`` names an imported project module."""
    tree = ast.parse(path.read_text(), str(path))
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            aliases.update({a.asname: a.name for a in node.names if a.asname and a.name in modules})
        elif isinstance(node, ast.ImportFrom) and node.module:
            aliases.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names
                            if f"{node.module}.{a.name}" in modules})
    return [f"{aliases[n.value.id]}.{n.attr}" for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in aliases
            and n.attr.startswith("_") and not n.attr.startswith("__")]


def graph() -> dict[str, set[str]]:
    modules = module_files()
    g = {m: set() for m in modules}
    for m, f in modules.items():
        for target, _ in imports_of(m, f, modules):
            if target in modules and target != m:
                g[m].add(target)
    return g


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    colour, stack = {}, []

    def visit(u):
        colour[u] = 1
        stack.append(u)
        for v in sorted(g[u]):
            if colour.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if colour.get(v) is None:
                found = visit(v)
                if found:
                    return found
        stack.pop()
        colour[u] = 2
        return None

    for u in sorted(g):
        if colour.get(u) is None:
            found = visit(u)
            if found:
                return found
    return None


def owner(module: str) -> str:
    """The package a module belongs to for the private-name rule: modi.<sub> or explorer."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "modi" else parts[0]


def test_import_modi_loads_no_gl_and_no_explorer():
    code = ("import modi, sys; modi.Model; modi.read_bvh; "
            "bad = {'moderngl', 'glfw', 'imgui_bundle', 'explorer', 'OpenGL'} & {m.split('.')[0] for m in sys.modules};"
            "assert not bad, bad")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_no_import_cycles():
    g = graph()
    assert sum(len(v) for v in g.values()) > 100  # the walk really saw the imports
    assert find_cycle(g) is None, " -> ".join(find_cycle(g))


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_modi_never_imports_explorer_or_gl():
    modules = module_files()
    bad = [(m, t) for m, f in modules.items() if m.startswith("modi")
           for t, _ in imports_of(m, f, modules)
           if t.split(".")[0] in ("explorer", "moderngl", "glfw", "imgui_bundle", "OpenGL")]
    assert not bad


def test_no_private_name_imported_across_packages():
    modules = module_files()
    bad = []
    for m, f in modules.items():
        for target, name in imports_of(m, f, modules):
            if target.split(".")[0] not in PACKAGES or owner(target) == owner(m):
                continue
            private_module = any(p.startswith("_") and p != "__init__" for p in target.split("."))
            if private_module or (name or "").startswith("_"):
                bad.append(f"{m} imports {target}{'.' + name if name else ''}")
        bad += [f"{m} uses {used}" for used in private_attributes_of_modules(f, modules)
                if owner(used.rpartition(".")[0]) != owner(m)]
    assert not bad, bad


def test_explorer_uses_modi_through_its_public_api():
    """explorer/ may import names that ``modi`` exports, or public modules of modi's subpackages."""
    modules = module_files()
    bad = []
    for m, f in modules.items():
        if not m.startswith("explorer"):
            continue
        for target, name in imports_of(m, f, modules):
            if target.startswith("modi") and name and name not in modi._EXPORTS:
                bad.append(f"{m}: {target}.{name}")
    assert not bad, bad


def test_public_api_names_resolve():
    for name in modi.__all__:
        assert getattr(modi, name) is not None, name


def test_pyproject_lists_every_package():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {m for m, f in module_files().items() if f.name == "__init__.py"} | {"modi.assets", "explorer.shaders"}
    assert listed == found
