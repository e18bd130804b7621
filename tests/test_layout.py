"""The one-way doors between the parts (docs/architecture.md, "Who may import whom"), read from the source
with ``ast``: every import of every .py file, at any depth (inside functions, ``try``, ``if
TYPE_CHECKING``), relative ones resolved, and ``importlib.import_module`` / ``__import__`` of a literal
name. Inside ``tools/``: cli -> bench, logger, capture; bench -> logger, capture; logger -> capture;
capture -> nothing above it; no command module imports another. Below ``tools/``: nothing imports
``tools``."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SKIP = {".git", ".venv", "__pycache__", "build", "out"}
BELOW_TOOLS = ("drivers", "fusion", "hil", "firmware_sim")
COMMANDS = "tools.cli.commands"


def module_name(path: Path) -> str:
    """The dotted module a file under ROOT is (``pkg/__init__.py`` is ``pkg``)."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported(source: str, module: str, is_package: bool = False) -> Iterator[tuple[int, str]]:
    """(line, dotted name) of everything ``source`` (the text of ``module``) imports. ``from M import a``
    gives M and M.a (``a`` may be a submodule); a relative import is resolved against ``module``."""
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1] if package else []
                base = ".".join([*anchor, *([node.module] if node.module else [])])
            yield node.lineno, base
            for alias in node.names:
                if alias.name != "*":
                    yield node.lineno, f"{base}.{alias.name}" if base else alias.name
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__"):
                yield node.lineno, node.args[0].value


def within(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


def sources() -> Iterator[tuple[Path, str]]:
    for path in sorted(ROOT.rglob("*.py")):
        if not SKIP.intersection(path.relative_to(ROOT).parts[:-1]) and not path.name.endswith("_pb2.py"):
            yield path, module_name(path)


def imports_of(path: Path, module: str) -> list[tuple[int, str]]:
    return list(imported(path.read_text(), module, path.name == "__init__.py"))


def rule(module: str) -> tuple[str, ...]:
    """The packages ``module`` may not import (its own package aside)."""
    if module.split(".")[0] in BELOW_TOOLS:
        return ("tools",)
    if within(module, "tools.capture"):
        return ("tools.logger", "tools.cli", "tools.bench")
    if within(module, "tools.logger"):
        return ("tools.cli", "tools.bench")
    if within(module, "tools.bench"):  # the HIL bench: uses the logger and the capture layer
        return ("tools.cli",)
    if module in ("tools", "tools.errors"):  # shared by the rooms, above none of them
        return ("tools.capture", "tools.logger", "tools.cli", "tools.bench")
    return ()


def test_every_part_imports_only_below_it() -> None:
    checked = set()
    wrong = []
    for path, module in sources():
        for line, name in imports_of(path, module):
            checked.add(module.split(".")[0])
            for banned in rule(module):
                if within(name, banned):
                    wrong.append(f"{path.relative_to(ROOT)}:{line}: {module} imports {name}")
    assert not wrong, "\n".join(wrong)
    assert set(BELOW_TOOLS) | {"tools", "tests"} <= checked  # the walk did reach every part


def test_no_command_module_imports_another() -> None:
    found = [(p, m) for p, m in sources() if within(m, COMMANDS) and m != COMMANDS]
    assert len(found) >= 13  # one a command
    wrong = [f"{path.relative_to(ROOT)}:{line}: {module} imports {name}"
             for path, module in found for line, name in imports_of(path, module)
             if within(name, COMMANDS) and name != module]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize(("source", "name"), [
    ("import tools.cli", "tools.cli"),
    ("def f():\n    from tools import cli\n", "tools.cli"),
    ("try:\n    pass\nexcept ImportError:\n    import tools.logger.recorder as r\n", "tools.logger.recorder"),
    ("if TYPE_CHECKING:\n    from ...logger import process\n", "tools.logger.process"),
    ("from ..plots import pyplot\n", "tools.cli.plots"),
    ("from . import log\n", "tools.cli.commands.log"),
    ("importlib.import_module('tools.cli.commands.demo')", "tools.cli.commands.demo"),
])
def test_the_reading_finds_imports_at_any_depth(source: str, name: str) -> None:
    """Each form an import can take is seen (read as if it were tools/cli/commands/batch.py)."""
    assert name in {n for _, n in imported(source, "tools.cli.commands.batch")}
