"""The layout ``docs/design/architecture.md`` states, checked on the source: each layer imports
only the layers above it, no import cycle, no module over 400 lines (but the weight solvers),
and no function outside ``asrl.kernels`` takes an accelerator flag."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "asrl"
LAYERS = [
    ("start-up", ("jit",)),
    ("math", ("distributions", "votes", "weight_strategies", "heldout_weights", "advantage_scaling",
              "normalize", "replay", "device")),
    ("networks", ("nets",)),
    ("envs", ("envs",)),
    ("rollouts", ("rollout", "logger")),
    ("Fisher products", ("fisher",)),
    ("trust region", ("trust_region",)),
    ("kernels", ("kernels",)),
    ("methods", ("algos", "callbacks", "evaluation", "methods_info")),
    ("experiments", ("experiments",)),
    ("interface", ("cli",)),
]  # fmt: skip
"""Top to bottom, as the table of docs/design/architecture.md."""
MAX_LINES = 400
LONG_ON_PURPOSE = {"weight_strategies.py", "classic_dynamics.py"}
"""weight_strategies: the three strategies and their solvers read as one; classic_dynamics: numba
caches a kernel by its own file only, so the fused rollout sits beside the physics it inlines."""


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _layer(module: str) -> int | None:
    found = None
    for i, (_, prefixes) in enumerate(LAYERS):
        for p in prefixes:
            if module == f"asrl.{p}" or module.startswith(f"asrl.{p}."):
                found = i
    return found


def _imports(path: Path) -> list[str]:
    """asrl modules imported anywhere in ``path`` (functions included), except under
    ``if TYPE_CHECKING:``."""
    out: list[str] = []

    def visit(node: ast.AST, hidden: bool) -> None:
        for child in ast.iter_child_nodes(node):
            skip = hidden or (
                isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test)
            )
            if not skip and isinstance(child, ast.ImportFrom) and child.module:
                out.append(child.module)
                out.extend(f"{child.module}.{a.name}" for a in child.names)
            elif not skip and isinstance(child, ast.Import):
                out.extend(a.name for a in child.names)
            visit(child, skip)

    visit(ast.parse(path.read_text()), False)
    return [m for m in out if m.startswith("asrl")]


def test_every_module_has_a_layer_and_imports_only_layers_above() -> None:
    modules = _modules()
    upward = []
    for name, path in modules.items():
        if name == "asrl":
            continue  # the package: lazy re-exports of the public names
        mine = _layer(name)
        assert mine is not None, f"{name} is in no layer of docs/design/architecture.md"
        for target in _imports(path):
            theirs = _layer(target) if target in modules else None
            if theirs is not None and theirs > mine:
                upward.append(f"{name} ({LAYERS[mine][0]}) imports {target} ({LAYERS[theirs][0]})")
    assert not upward, upward


def test_no_import_cycle_at_module_level() -> None:
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text())
        deps = set()
        for node in tree.body:  # module level only: a function's import runs when it is called
            if isinstance(node, ast.ImportFrom) and node.module:
                deps |= {m for m in (node.module, *(f"{node.module}.{a.name}" for a in node.names))
                         if m in modules}  # fmt: skip
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name in modules}
        graph[name] = deps - {name}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in graph[node]:
            assert state.get(dep) != 1, f"import cycle: {' -> '.join([*stack, node, dep])}"
            if dep not in state:
                visit(dep, [*stack, node])
        state[node] = 2

    for name in graph:
        if name not in state:
            visit(name, [])


def test_no_module_over_400_lines() -> None:
    long = {str(p.relative_to(SRC)): n for p in SRC.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_LINES
            and p.name not in LONG_ON_PURPOSE}  # fmt: skip
    assert not long, long


def test_no_accelerator_flag_outside_the_kernel_selection() -> None:
    flagged = []
    for path in SRC.rglob("*.py"):
        if path.is_relative_to(SRC / "kernels"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                names = [a.arg for a in (*node.args.args, *node.args.kwonlyargs)]
                flagged += [f"{path.name}:{node.name}({n})" for n in names
                            if n in ("fast", "closed_form", "numpy_update")]  # fmt: skip
    assert not flagged, flagged
