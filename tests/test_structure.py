"""The codebase's shape rules: short functions, kernels with few arguments, no reach into private state."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "gran_env")
#: Most parameters a compiled kernel takes (group the rest into named tuples, sim.kernels.groups).
MAX_KERNEL_PARAMS = 15
#: Longest function, in lines (decorators and docstring included).
MAX_FUNCTION_LINES = 80


def _modules(packages=PACKAGES):
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob("*.py"))


def _functions(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    return [node for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))]


def _is_kernel(fn) -> bool:
    for dec in fn.decorator_list:
        call = dec.func if isinstance(dec, ast.Call) else dec
        name = call.attr if isinstance(call, ast.Attribute) else getattr(call, "id", "")
        if name in ("njit", "pnjit", "jit"):
            return True
    return False


def _where(path, fn) -> str:
    return f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_kernels_take_at_most_15_parameters(path):
    too_many = [f"{_where(path, fn)} ({len(fn.args.args)})" for fn in _functions(path)
                if _is_kernel(fn) and len(fn.args.args) + len(fn.args.kwonlyargs) > MAX_KERNEL_PARAMS]  # fmt: skip
    assert not too_many, f"kernels with more than {MAX_KERNEL_PARAMS} parameters: {too_many}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_functions_are_at_most_80_lines(path):
    long = [f"{_where(path, fn)} ({fn.end_lineno - fn.lineno + 1 + len(fn.decorator_list)})" for fn in _functions(path)
            if fn.end_lineno - fn.lineno + 1 + len(fn.decorator_list) > MAX_FUNCTION_LINES]  # fmt: skip
    assert not long, f"functions longer than {MAX_FUNCTION_LINES} lines: {long}"


@pytest.mark.parametrize("path", _modules(PACKAGES + ("examples",)), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_reads_another_objects_private_attributes(path):
    """``obj._name`` only on ``self`` / ``cls`` (a module's own private names are fine)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    bad = []
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
            continue
        owner = node.value
        if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
            continue
        bad.append(f"{path.relative_to(ROOT)}:{node.lineno} .{node.attr}")
    assert not bad, f"private attributes read from outside their object: {bad}"


def test_every_package_is_in_the_wheel():
    """pyproject.toml lists the packages explicitly: each folder with an ``__init__.py`` must be there."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("sim", "gran_env")
             for p in (ROOT / top).rglob("__init__.py")}  # fmt: skip
    assert found == listed
