"""Docs are tested: docstring examples run, and every public name is documented."""

import doctest
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
SUBPACKAGES = ["admittance.blocks", "admittance.diagrams", "admittance.analysis"]


def all_modules():
    names = []
    for pkg_name in SUBPACKAGES:
        pkg = importlib.import_module(pkg_name)
        names.append(pkg_name)
        names += [m.name for m in pkgutil.iter_modules(pkg.__path__, pkg_name + ".")]
    return names


@pytest.mark.parametrize("module_name", all_modules())
def test_docstring_examples_run(module_name):
    module = importlib.import_module(module_name)
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE
                             | doctest.ELLIPSIS, verbose=False)
    assert result.failed == 0


@pytest.mark.parametrize("module_name", all_modules())
def test_modules_and_public_callables_have_docstrings(module_name):
    module = importlib.import_module(module_name)
    assert module.__doc__, f"{module_name} has no module docstring"
    for name in getattr(module, "__all__", []):
        obj = getattr(module, name)
        if inspect.isclass(obj) or inspect.isfunction(obj):
            assert obj.__doc__, f"{module_name}.{name} has no docstring"


def documented_names(page):
    text = (DOCS / "api" / page).read_text()
    return set(re.findall(r"^\.\. auto(?:class|function|exception|data):: (\w+)", text, re.M))


@pytest.mark.parametrize("pkg_name,page", [("admittance.blocks", "blocks.rst"),
                                           ("admittance.diagrams", "diagrams.rst")])
def test_every_public_name_is_on_its_api_page(pkg_name, page):
    pkg = importlib.import_module(pkg_name)
    missing = sorted(set(pkg.__all__) - documented_names(page))
    assert not missing, f"public names missing from docs/api/{page}: {missing}"


def test_every_public_block_has_a_runnable_example():
    from admittance.blocks import Block

    pkg = importlib.import_module("admittance.blocks")
    for name in pkg.__all__:
        obj = getattr(pkg, name)
        if inspect.isclass(obj) and issubclass(obj, Block) and obj.category is not None \
                and obj.__module__ != "admittance.blocks.block":
            assert ">>>" in (obj.__doc__ or ""), f"block {name} has no Examples section"
