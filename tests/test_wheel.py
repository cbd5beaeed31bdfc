"""An installed wheel (not the editable checkout) runs from another working directory.

Known answers: the version string, the package imported from the install
target (not from this checkout), the shipped synthesis spec found as package
data (`hsttune synth hinf`), and a tune of the shipped classical spec that
validates.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    base = tmp_path_factory.mktemp("wheel")
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet",
                          "-w", str(base / "dist"), str(ROOT)],
                         capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    whl = next((base / "dist").glob("hsttune-*.whl"))
    target = base / "site"
    out = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet",
                          "--target", str(target), str(whl)], capture_output=True, text=True,
                         check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    env = dict(os.environ, PYTHONPATH=str(target), MPLBACKEND="Agg")

    def run(*args, timeout=300):
        return subprocess.run([sys.executable, *args], cwd=elsewhere, env=env,
                              capture_output=True, text=True, timeout=timeout, check=False)

    return target, elsewhere, run


@pytest.mark.slow
def test_wheel_has_the_package_and_its_data(installed):
    target, _, run = installed
    p = run("-c", "import hsttune, hsttune.spec.specfile as s; print(hsttune.__file__); "
                  "print(s.shipped_spec('classical'))")
    assert p.returncode == 0, p.stderr
    where, spec = p.stdout.split()
    assert Path(where).is_relative_to(target) and Path(spec).is_relative_to(target)
    assert (target / "hsttune" / "spec" / "data" / "hinf-synthesis.toml").is_file()
    v = run("-m", "hsttune", "--version")
    assert v.returncode == 0 and v.stdout.strip().startswith("hsttune 0.")


@pytest.mark.slow
def test_installed_cli_runs_synth_and_tune_from_elsewhere(installed):
    target, elsewhere, run = installed
    p = run("-m", "hsttune", "synth", "hinf", "--out", "syn")
    assert p.returncode == 0, p.stderr[-2000:]
    assert (elsewhere / "syn" / "design.json").is_file()
    spec = target / "hsttune" / "spec" / "data" / "classical.toml"
    t = run("-m", "hsttune", "tune", str(spec), "--out", "cl", "--quiet")
    assert t.returncode == 0, t.stderr[-2000:]
    assert "validated design" in t.stdout and (elsewhere / "cl" / "coefficients.h").is_file()
