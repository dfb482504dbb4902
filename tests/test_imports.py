"""Import hygiene of src/vipfluid, read statically (nothing is imported): no import cycles
(lazy imports inside functions included), no library module importing the command line
(vipfluid.cli), and no private ``_name`` imported from another package."""
import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

# private names still imported across packages, each with the change that removes it
PENDING: set = set()    # private names still crossing packages (none)


def _modules() -> dict[str, tuple[Path, bool]]:
    mods = {}
    for p in (SRC / "vipfluid").rglob("*.py"):
        parts = list(p.relative_to(SRC).with_suffix("").parts)
        pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if pkg else parts)] = (p, pkg)
    return mods


def _imports():
    """(edges module -> modules it imports, [(module, from-module, private name)])."""
    mods = _modules()
    edges = {m: set() for m in mods}
    private = []
    for m, (p, pkg) in mods.items():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                edges[m] |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = m.split(".") if pkg else m.split(".")[:-1]
                    base = base[: len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module
                for a in node.names:
                    if f"{target}.{a.name}" in mods:
                        edges[m].add(f"{target}.{a.name}")
                    elif target in mods:
                        edges[m].add(target)
                        if a.name.startswith("_") and not a.name.startswith("__"):
                            private.append((m, target, a.name))
    return edges, private


def _package(mod: str) -> str:
    return ".".join(mod.split(".")[:2])       # vipfluid.eval.job -> vipfluid.eval


def test_no_import_cycles():
    edges, _ = _imports()
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):                              # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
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
                cycles.append(sorted(comp))
    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_no_library_module_imports_the_cli():
    edges, _ = _imports()
    offenders = sorted(m for m, e in edges.items() if "vipfluid.cli" in e and m not in ("vipfluid.__main__",))
    assert not offenders, f"these import vipfluid.cli (move what they need into the library): {offenders}"


def test_no_private_names_across_packages():
    _, private = _imports()
    crossing = {(m, t, n) for m, t, n in private if _package(m) != _package(t)}
    assert crossing <= PENDING, f"private names imported across packages: {sorted(crossing - PENDING)}"
