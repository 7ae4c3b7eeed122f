"""The package installs as one import name with three subpackages."""

import importlib
import importlib.metadata

import pytest


@pytest.mark.parametrize("name", ["admittance.blocks", "admittance.diagrams",
                                  "admittance.analysis"])
def test_subpackages_import(name):
    mod = importlib.import_module(name)
    assert mod.__doc__


def test_admittance_is_a_namespace_without_folder_of_its_own():
    import admittance

    assert getattr(admittance, "__file__", None) is None  # implicit namespace package


def test_version_comes_from_metadata():
    import admittance.blocks

    assert admittance.blocks.__version__ == importlib.metadata.version("admittance")
