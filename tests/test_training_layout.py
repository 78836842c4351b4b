"""The declared layout of training/: imports run down the layers, no private names cross modules,
the SB3 and MARL stacks stay apart, local imports only for optional heavy dependencies, no circle.

Package code only (tests are exempt). A module's place is :data:`LAYERS`; a module that is not
declared there fails the test, so a new module is placed on purpose.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "training"

LAYERS: tuple[tuple[str, ...], ...] = (
    # helpers: a run directory, command-line types, procedural worlds, intervals
    ("training", "training.shipped", "training.runs", "training.cli", "training.worlds", "training.stats"),
    ("training.config",),
    ("training.rollout", "training.rollout.episodes", "training.rollout.video"),
    # the two stacks, side by side
    ("training.sb3", "training.sb3.vec_adapter", "training.sb3.batched_adapter", "training.sb3.envs",
     "training.sb3.policies", "training.sb3.model", "training.sb3.callbacks", "training.sb3.run",
     "training.sb3.lagrangian",
     "training.marl", "training.marl.config", "training.marl.agent", "training.marl.checkpoint",
     "training.marl.train", "training.marl.__main__"),
    ("training.reports", "training.reports.front", "training.reports.report", "training.reports.readme_tables",
     "training.reports.marl_table", "training.reports.dual_table"),
    ("training.evaluation", "training.evaluation.results",
     "training.evaluation.policies", "training.evaluation.selection", "training.evaluation.sweeps",
     "training.evaluation.suite"),
    # the commands: each imports only the layers below, never another command
    ("training.train", "training.lagrangian", "training.evaluate", "training.marl_eval", "training.main",
     "training.sweep", "training.throughput", "training.convert_stats", "training.rllib_example",
     "training.readme_tables", "training.world_acceptance", "training.select"),
)
"""Lowest first. Within a layer a module may import the ones listed before it, except in the
last layer (the commands), whose modules never import each other."""

HEAVY = ("torch", "torchrl", "tensordict", "stable_baselines3", "ray", "matplotlib", "imageio", "casadi",
         "nmr_env.torchrl_env")
"""What a function may import locally (optional or slow to import); ``nmr_env.torchrl_env`` is
the TorchRL env, which imports torchrl."""

STACKS = ("training.sb3", "training.marl")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
RANK = {m: (i, j) for i, layer in enumerate(LAYERS) for j, m in enumerate(layer)}


class Import:
    def __init__(self, module: str, target: str, names: list[str], line: int, local: bool, commented: bool):
        self.module, self.target, self.names, self.line = module, target, names, line
        self.local, self.commented = local, commented

    def __repr__(self) -> str:
        return f"{MODULES[self.module].relative_to(ROOT)}:{self.line} imports {self.target}"


def _imports(module: str) -> list[Import]:
    path = MODULES[module]
    text = path.read_text()
    lines = text.splitlines()
    tree = ast.parse(text)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    top = {id(n) for n in tree.body}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.module == "__future__":
                continue
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            names = [a.name for a in node.names]
            # `from . import x` / `from .pkg import mod` name modules, not attributes
            targets = [(f"{base}.{n}", []) if f"{base}.{n}" in MODULES else (base, [n]) for n in names]
        else:
            continue
        local = id(node) not in top and not _in_type_checking(tree, node)
        found += [Import(module, t, n, node.lineno, local, _commented(lines, node)) for t, n in targets]
    return found


def _in_type_checking(tree: ast.Module, node: ast.AST) -> bool:
    return any(isinstance(stmt, ast.If) and "TYPE_CHECKING" in ast.unparse(stmt.test)
               and any(n is node for n in ast.walk(stmt)) for stmt in tree.body)


def _commented(lines: list[str], node: ast.stmt) -> bool:
    """A comment on the import's own line, or on the line above its block of imports (groups
    separated by a blank line, as isort writes them, are one block)."""
    if "#" in lines[node.end_lineno - 1]:
        return True
    i = node.lineno - 2
    while i >= 0 and (not lines[i].strip() or lines[i].strip().startswith(("import ", "from "))):
        i -= 1
    return i >= 0 and lines[i].strip().startswith("#")


IMPORTS = [imp for m in MODULES for imp in _imports(m)]
INTERNAL = [imp for imp in IMPORTS if imp.target == "training" or imp.target.startswith("training.")]


def _owner(target: str) -> str:
    """The declared module an import reaches (``training.sb3.model`` for ``training.sb3.model.X``)."""
    while target not in MODULES and "." in target:
        target = target.rpartition(".")[0]
    return target


def test_every_module_has_a_declared_place():
    undeclared = sorted(set(MODULES) - set(RANK))
    gone = sorted(set(RANK) - set(MODULES))
    assert not undeclared, f"modules without a layer in LAYERS: {undeclared}"
    assert not gone, f"LAYERS names modules that do not exist: {gone}"


def test_imports_run_down():
    last = len(LAYERS) - 1
    up = []
    for imp in INTERNAL:
        src, dst = RANK[imp.module], RANK[_owner(imp.target)]
        if not dst < src or (src[0] == dst[0] == last):
            up.append(imp)
    assert not up, "imports that do not run down the layers: " + "; ".join(map(repr, up))


def test_no_module_imports_another_modules_private_name():
    private = [imp for imp in IMPORTS if any(n.startswith("_") for n in imp.names)
               or any(part.startswith("_") and part != "__main__" for part in imp.target.split("."))]
    assert not private, "private names imported across modules: " + "; ".join(map(repr, private))


def test_the_stacks_never_import_each_other():
    crossing = [imp for imp in INTERNAL for a, b in (STACKS, STACKS[::-1])
                if (imp.module == a or imp.module.startswith(a + "."))
                and (_owner(imp.target) == b or _owner(imp.target).startswith(b + "."))]
    assert not crossing, "sb3/ and marl/ import each other: " + "; ".join(map(repr, crossing))


def test_nothing_below_evaluation_imports_it():
    below = [imp for imp in INTERNAL if _owner(imp.target).startswith("training.evaluation")
             and RANK[imp.module][0] < RANK["training.evaluation"][0]]
    assert not below, "; ".join(map(repr, below))


def _heavy(target: str) -> bool:
    return any(target == h or target.startswith(h + ".") for h in HEAVY)


def test_local_imports_are_only_heavy_optional_dependencies_with_a_comment():
    local = [imp for imp in IMPORTS if imp.local]
    bad = [imp for imp in local if not _heavy(imp.target)]
    assert not bad, "function-local imports of what is neither optional nor heavy: " + "; ".join(map(repr, bad))
    silent = [imp for imp in local if not imp.commented]
    assert not silent, "function-local imports without a comment saying why: " + "; ".join(map(repr, silent))


def test_no_import_circle_counting_local_imports():
    graph = {m: sorted({_owner(i.target) for i in INTERNAL if i.module == m} - {m}) for m in MODULES}
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for n in graph[m]:
            if state.get(n) == 1:
                pytest.fail("import circle: " + " -> ".join([*path[path.index(n):], n]))
            if n not in state:
                visit(n, [*path, n])
        state[m] = 2

    for m in MODULES:
        if m not in state:
            visit(m, [m])


def test_the_rules_see_what_they_check():
    # the walk finds local imports and resolves relative ones, so the rules above are not vacuous
    assert any(imp.local and imp.target.startswith("stable_baselines3") for imp in IMPORTS)
    assert any(imp.module == "training.sb3.lagrangian" and imp.target == "training.sb3.run" for imp in INTERNAL)
    assert RANK["training.runs"] < RANK["training.sb3.run"] < RANK["training.evaluation.suite"]
