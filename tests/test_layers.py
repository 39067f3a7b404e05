"""Imports flow one way: a module may import its own layer and the layers below it, never one
above (the order is the README's layout section)."""

from __future__ import annotations

import ast
from pathlib import Path

import enquery

LAYERS = [
    {"__init__", "__version__", "errors", "limits", "hashing", "configuration", "recipes", "fileio",
     "paths", "locks", "progress"},
    {"configs"},
    {"envs"}, {"rollouts"}, {"evaluate"}, {"checkpoints"}, {"datasets"}, {"agents"},
    {"queries"}, {"teachers"}, {"reward"}, {"active"}, {"align"}, {"explain"}, {"viz"}, {"jobs"},
    {"hub"}, {"runs"}, {"study"}, {"experiments"}, {"pipeline"}, {"cli"}, {"bench"},
]
RANK = {name: i for i, layer in enumerate(LAYERS) for name in layer}
ROOT = Path(enquery.__file__).parent


def _imported(tree: ast.AST) -> set[str]:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("enquery.")}
        elif isinstance(node, ast.ImportFrom) and node.module:
            parts = node.module.split(".")
            if parts[0] != "enquery":
                continue
            out |= {parts[1]} if len(parts) > 1 else {a.name for a in node.names}
    return out


def test_every_package_is_in_a_layer() -> None:
    names = {p.stem if p.is_file() else p.name for p in ROOT.iterdir()
             if (p.suffix == ".py" or (p / "__init__.py").is_file())}
    assert names <= set(RANK), sorted(names - set(RANK))


def test_no_import_runs_back_up_the_layers() -> None:
    violations = []
    for file in sorted(ROOT.rglob("*.py")):
        rel = file.relative_to(ROOT)
        own = rel.parts[0].removesuffix(".py")
        for target in _imported(ast.parse(file.read_text())):
            if rel == Path("__init__.py") and target == "hub":
                continue  # the package's front door re-exports the Python API lazily
            if RANK[target] > RANK[own]:
                violations.append(f"{rel} imports enquery.{target}")
    assert violations == []


def test_import_enquery_envs_registers_the_env() -> None:
    import gymnasium as gym

    import enquery.envs  # noqa: F401

    assert "enquery/SocialNav-v0" in gym.registry


def test_import_enquery_is_light() -> None:
    """``import enquery`` loads no simulator, torch or gymnasium (a fast CLI start and an
    interruptible one: Ctrl-C is handled from the first instant)."""
    import subprocess
    import sys

    code = ("import sys, enquery, enquery.cli; "
            "print(sorted(m for m in ('torch', 'pybullet', 'gymnasium', 'typer') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def _module_graph() -> dict[str, set[str]]:
    """Each enquery module -> the enquery modules it imports (at any depth of the file)."""
    modules = {".".join(("enquery", *f.relative_to(ROOT).with_suffix("").parts)).removesuffix(
        ".__init__"): f for f in ROOT.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, file in modules.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names if a.name.startswith("enquery.")}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                    and node.module.startswith("enquery"):
                for a in node.names:
                    full = f"{node.module}.{a.name}"
                    targets.add(full if full in modules else node.module)
        graph[name] = {t for t in targets if t in modules and t != name}
    return graph


def test_no_import_circle() -> None:
    """No two modules import each other, directly or through others (package front doors that
    re-export their own modules lazily aside)."""
    graph = _module_graph()
    fronts = {"enquery", "enquery.cli"}  # import their submodules by name, lazily
    cycles = []
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if nxt in fronts or nxt.startswith(node + "."):
                continue
            if state.get(nxt) == 1:
                cycles.append([*path[path.index(nxt):], nxt] if nxt in path else [node, nxt])
            elif nxt not in state:
                visit(nxt, [*path, nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state and node not in fronts:
            visit(node, [node])
    assert cycles == []


def test_no_function_over_80_lines_outside_bench() -> None:
    long = []
    for file in sorted(ROOT.rglob("*.py")):
        if "bench" in file.relative_to(ROOT).parts:
            continue
        for node in ast.walk(ast.parse(file.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > 80:
                    long.append(f"{file.relative_to(ROOT)}:{node.name} ({lines} lines)")
    assert long == []
