"""The package's layers, read from the source (every import, at module level or inside a function):
the engine never imports the host side, and no module imports itself round a circle."""

import ast
from pathlib import Path

import seaice_jax

ROOT = Path(seaice_jax.__file__).resolve().parent

#: the pure engine: usable under jit, grad and vmap, no files, no host loop
ENGINE = ["config", "params", "state", "errors", "safe", "geometry", "integrator", "overlap", "partition", "bonds",
          "fracture", "contact", "forcing", "step", "timestep", "rollout", "ensemble", "energy", "_version"]
#: what the engine must never import
HOST = ["driver", "io", "cli", "plots", "calibrate", "runconfig", "checkpoint", "trajectory", "scene"]


def _modules() -> dict:
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _graph() -> dict:
    """``{module: {modules it imports}}`` over seaice_jax, relative imports resolved; ``from X
    import name`` counts as importing ``X.name`` when that is a module, else ``X``."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package[: len(package) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                for alias in node.names:
                    sub = f"{target}.{alias.name}"
                    deps.add(sub if sub in mods else target)
            elif isinstance(node, ast.Import):
                deps.update(alias.name for alias in node.names)
        graph[name] = {d for d in deps if d in mods and d != name}
    return graph


def _cycles(graph: dict) -> list:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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


def test_the_graph_is_read():
    """The reader finds real edges (so the checks below can fail): the driver imports the engine."""
    g = _graph()
    assert {"seaice_jax.rollout", "seaice_jax.io", "seaice_jax.contact"} <= g["seaice_jax.driver"]
    assert "seaice_jax.contact" in g["seaice_jax.step"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_engine_never_imports_the_host_side():
    g = _graph()
    bad = {}
    for mod in ENGINE:
        name = f"seaice_jax.{mod}"
        assert name in g, f"{name}: listed as engine but not found"
        up = sorted(d for d in g[name] if d == "seaice_jax"
                    or any(d == f"seaice_jax.{h}" or d.startswith(f"seaice_jax.{h}.") for h in HOST))
        if up:
            bad[name] = up
    assert not bad, f"engine modules importing the host side: {bad}"


def test_no_import_circles():
    assert _cycles(_graph()) == []


def test_no_module_over_about_500_lines_in_calibrate_and_cli():
    sizes = {p.name: len(p.read_text().splitlines()) for d in ("calibrate", "cli") for p in (ROOT / d).glob("*.py")}
    assert sizes and max(sizes.values()) <= 550, sizes
