"""The architecture holds: five one-way layers, no private names across modules.

The layer contract lives in pyproject.toml (``[tool.importlinter]``) and is
checked by import-linter's own ``lint-imports``; the other rules are read off
the source with ``ast``.
"""

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "hsttune"
MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_import_contract_is_kept():
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    assert exe, "import-linter is a test dependency (pyproject.toml [test])"
    p = subprocess.run([exe, "--config", str(ROOT / "pyproject.toml")], cwd=ROOT,
                       capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-2000:]
    assert "2 kept, 0 broken" in p.stdout


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_name_is_imported_from_another_module(path):
    tree = ast.parse(path.read_text())
    bad = [f"{n.module}.{a.name}" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)
           and n.module and n.module.startswith("hsttune")
           for a in n.names if a.name.startswith("_") and a.name != "__version__"]
    assert not bad, bad


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_function_returns_a_tuple_of_more_than_three(path):
    """Solvers return small named records (STYLE.md), not long tuples."""
    tree = ast.parse(path.read_text())
    long = [f"{path.name}:{n.lineno}" for n in ast.walk(tree) if isinstance(n, ast.Return)
            and isinstance(n.value, ast.Tuple) and len(n.value.elts) > 3]
    assert not long, long


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_stay_a_few_hundred_lines(path):
    assert len(path.read_text().splitlines()) <= 500


def test_no_line_over_100_characters():
    """pyproject.toml's ``[tool.ruff] line-length = 100``, over the package, tests and bench."""
    long = [f"{p.relative_to(ROOT)}:{i}" for d in ("hsttune", "tests", "bench")
            for p in sorted((ROOT / d).rglob("*.py"))
            for i, line in enumerate(p.read_text().splitlines(), 1) if len(line) > 100]
    assert not long, long
