"""The docstring examples of the public API run as written (against the installed package)."""

import doctest

import pytest

import ptcoupling
from ptcoupling import basis, field, model, mount, powertrain, table
from ptcoupling.fe import frame


@pytest.mark.parametrize("module", [basis, field, model, mount, powertrain, table, frame], ids=lambda m: m.__name__)
def test_docstring_examples(module):
    result = doctest.testmod(module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0, f"{module.__name__} has no example"
    assert result.failed == 0


def test_public_names_are_documented():
    for name in ptcoupling.__all__:
        obj = getattr(ptcoupling, name)
        assert obj.__doc__ and len(obj.__doc__.strip()) > 20, name
