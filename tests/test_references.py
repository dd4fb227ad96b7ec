"""Every reference resolves: the dotted names (``asrl.x.y``, ``module.func``, ``Class.attr``) and
the repository paths (``tests/test_x.py``, ``docs/guide/x.md``) written in the docstrings, the
docs and the README name something that exists. (mkdocs ``--strict`` checks the links between
pages; this checks what a link checker cannot see.)"""

from __future__ import annotations

import ast
import importlib
import re
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "asrl"
FULL_NAME = re.compile(r"(?<![\w./-])asrl(?:\.[A-Za-z_]\w*)+")
SHORT_NAME = re.compile(
    r"``([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?:\(\))?``|`([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?:\(\))?`"
)
FILE_SUFFIXES = {"py", "md", "json", "csv", "yml", "yaml", "pt", "txt", "toml", "gif", "png", "tmp"}
PATH = re.compile(r"(?<![\w./-])((?:src|tests|benchmarks|docs)/[\w./*-]*[\w*])")


def _module_names() -> dict[str, str]:
    """Each asrl module by its full name."""
    out = {}
    for p in SRC.rglob("*.py"):
        parts = p.relative_to(SRC.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = name
    return out


MODULES = _module_names()
LEAVES: dict[str, list[str]] = {}
for _m in MODULES:
    LEAVES.setdefault(_m.rsplit(".", 1)[-1], []).append(_m)


@cache
def _classes() -> dict[str, list[str]]:
    """Class name -> the modules that define it."""
    out: dict[str, list[str]] = {}
    for name in MODULES:
        path = SRC.parent / (name.replace(".", "/") + ".py")
        if not path.exists():
            path = SRC.parent / name.replace(".", "/") / "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                out.setdefault(node.name, []).append(name)
    return out


def _resolves(module: str, attrs: list[str]) -> bool:
    try:
        obj = importlib.import_module(module)
    except ImportError:
        return False
    for a in attrs:
        if hasattr(obj, a):
            obj = getattr(obj, a)
            continue
        sub = f"{getattr(obj, '__name__', '')}.{a}"
        if sub in MODULES:
            obj = importlib.import_module(sub)
            continue
        annotations = getattr(obj, "__annotations__", {})
        fields = getattr(obj, "__dataclass_fields__", {})
        if isinstance(obj, type) and (a in annotations or a in fields or any(
                a in getattr(b, "__annotations__", {}) for b in obj.__mro__)):  # fmt: skip
            return True  # a declared attribute (set in __init__) or a dataclass field
        return False
    return True


def _full_name_ok(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        module = ".".join(parts[:i])
        if module in MODULES:
            return _resolves(module, parts[i:])
    return False


def _short_name_ok(name: str) -> bool | None:
    """True / False for a name that starts with an asrl module's or class's name; None for
    anything else (``torch.optim.Adam``, ``np.random``: not asrl's to check)."""
    head, *rest = name.split(".")
    if rest[-1] in FILE_SUFFIXES:
        return None  # a file name (``config.json``, ``trpo.py``), not a dotted name
    if head in LEAVES:
        if any(_resolves(m, rest) for m in LEAVES[head]):
            return True
        # ``config.steps_per_env``, ``kernels.fisher_product``: a variable named like a module,
        # holding one of asrl's objects; its attribute must exist on some asrl class
        return len(rest) == 1 and any(_resolves(m, [c, rest[0]]) for c, ms in _classes().items()
                                      for m in ms)  # fmt: skip
    if head in _classes():
        return any(_resolves(m, [head, *rest]) for m in _classes()[head])
    return None


def _texts() -> list[tuple[str, str]]:
    """(where, text) of every docstring in src/asrl and every docs page and the README."""
    out = []
    for p in sorted(SRC.rglob("*.py")):
        tree = ast.parse(p.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
                doc = ast.get_docstring(node, clean=False)
                if doc:
                    out.append((f"{p.relative_to(ROOT)}:{getattr(node, 'lineno', 1)}", doc))
            # attribute docstrings: a string statement after an assignment
            body = getattr(node, "body", [])
            if not isinstance(body, list):
                continue
            for prev, stmt in zip(body, body[1:], strict=False):
                if (isinstance(prev, ast.AnnAssign | ast.Assign) and isinstance(stmt, ast.Expr)
                        and isinstance(stmt.value, ast.Constant)
                        and isinstance(stmt.value.value, str)):  # fmt: skip
                    out.append((f"{p.relative_to(ROOT)}:{stmt.lineno}", stmt.value.value))
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        if p.name == "changelog.md":
            continue  # it names what was renamed or retired, on purpose
        out.append((str(p.relative_to(ROOT)), p.read_text()))
    return out


def dangling(texts: list[tuple[str, str]] | None = None) -> list[str]:
    """``where: name`` of every reference in ``texts`` (default: all of them) that resolves to
    nothing."""
    bad = []
    for where, text in _texts() if texts is None else texts:
        for name in set(FULL_NAME.findall(text)):
            if not _full_name_ok(name.rstrip(".")):
                bad.append(f"{where}: {name}")
        for a, b in SHORT_NAME.findall(text):
            name = a or b
            if name.startswith("asrl."):
                continue  # checked above
            if _short_name_ok(name) is False:
                bad.append(f"{where}: {name}")
        for path in set(PATH.findall(text)):
            path = path.rstrip(".")
            if "*" in path:  # a glob: something must match it
                if not any(ROOT.glob(path)):
                    bad.append(f"{where}: {path}")
                continue
            if not (ROOT / path).exists() and not (ROOT / "docs" / path).exists():
                bad.append(f"{where}: {path}")
    return sorted(set(bad))


def test_every_dotted_name_and_path_in_the_docs_and_docstrings_exists() -> None:
    bad = dangling()
    assert not bad, "dangling references:\n" + "\n".join(bad)


def test_the_check_finds_a_planted_dangling_name() -> None:
    planted = [("planted", "see ``trust_region.policy_fvp``, asrl.fast.mlp and tests/nope.py; "
                           "``fisher.kl_fvp``, ``Kernels.select`` and ``np.random`` exist "
                           "or are not asrl's")]  # fmt: skip
    assert dangling(planted) == ["planted: asrl.fast.mlp", "planted: tests/nope.py",
                                 "planted: trust_region.policy_fvp"]  # fmt: skip
