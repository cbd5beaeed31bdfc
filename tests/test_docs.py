"""The public API's docstring examples run and give the answers they print."""

import doctest
from pathlib import Path

import pytest

import hsttune.solve.tuner
import hsttune.spec.specfile

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("module", [hsttune.spec.specfile, hsttune.solve.tuner],
                         ids=lambda m: m.__name__)
def test_docstring_examples(module, monkeypatch):
    monkeypatch.chdir(ROOT)  # the examples name specs/classical.toml
    res = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 2 and res.failed == 0
