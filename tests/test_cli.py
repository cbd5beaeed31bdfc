"""``hsttune tune`` from the outside (issue 7): exit status, messages, results folders.

Exit 0 success, 1 infeasible, 2 bad input (one line ``FILE: KEY: ...``), 130
interrupted; a failed, infeasible or interrupted run leaves an existing results
folder byte for byte as it was.  Every subprocess runs with its working
directory in ``tmp_path``, so the default ``results/<spec name>/`` can never be
the repository's own.  Spec cases already in ``test_specs.py`` are not repeated.
"""

import dataclasses
import json
import math
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from procs import alive
from tomltext import toml_dumps
from hsttune.show.outputs import atomic_dir
from hsttune.spec.specfile import SpecError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
SPECS = ROOT / "specs"
INTERRUPTED = "hsttune: interrupted"
TIMING = ("time_s", "build_s", "solve_s", "validate_s")


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------

def shipped(name: str) -> dict:
    return tomllib.loads((SPECS / f"{name}.toml").read_text())


def quick(name="hinf", new_name="quick", **solver) -> dict:
    """A shipped spec with a small solver budget (and its own name)."""
    d = shipped(name)
    d["name"] = new_name
    d.setdefault("solver", {}).update(solver)
    return d


def block(d: dict, label: str) -> dict:
    return next(b for b in d["blocks"] if b["label"] == label)


def block_index(d: dict, label: str) -> int:
    return next(i for i, b in enumerate(d["blocks"]) if b["label"] == label)


def cli(args, cwd, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hsttune", *map(str, args)], cwd=cwd,
                          env=_env(), capture_output=True, text=True, timeout=timeout,
                          check=False)


def _env() -> dict:
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def _default_signals():  # a child of a background shell job would otherwise ignore SIGINT
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def snapshot(folder: Path) -> dict:
    """Every file and folder under ``folder``: relative path -> bytes (None for folders)."""
    return {str(p.relative_to(folder)): (None if p.is_dir() else p.read_bytes())
            for p in sorted(folder.rglob("*"))}


def leftovers(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(".tmp-"))


def fake_results(folder: Path) -> dict:
    """A small existing results folder; returns its snapshot."""
    (folder / "figs").mkdir(parents=True)
    (folder / "design.json").write_text('{"spec": {"name": "old"}}\n')
    (folder / "report.md").write_text("# the previous report\n")
    (folder / "figs" / "bode_loop.png").write_bytes(bytes(range(256)) * 4)
    return snapshot(folder)


def committed_results(folder: Path, name="hinf") -> dict:
    """A copy of a committed results folder (a small fake one if absent)."""
    src = ROOT / "results" / name
    if src.is_dir():
        shutil.copytree(src, folder)
        return snapshot(folder)
    return fake_results(folder)


def one_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip("\n").split("\n")
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}:\n{stderr}"
    return lines[0]


# --------------------------------------------------------------------------
# exit 2: bad input through the CLI, results folders untouched
# --------------------------------------------------------------------------

def _walk(d, head):
    """d[head...], where '@label' picks the block of that label out of a list."""
    for k in head:
        d = next(b for b in d if b["label"] == k[1:]) if str(k).startswith("@") else d[k]
    return d


def _set(path, value):
    """An edit of the parsed spec: set d[path...] = value (None deletes)."""
    def edit(d):
        node = _walk(d, path[:-1])
        if value is None:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    return edit


def _rename(path, new):
    def edit(d):
        node = _walk(d, path[:-1])
        node[new] = node.pop(path[-1])
    return edit


H = shipped("hinf")
B = {lab: f"blocks[{block_index(H, lab)}]"
     for lab in ("pid", "dipole1", "dipole2", "notch", "rolloff")}

# (id, edit of specs/hinf.toml, KEY in the message, fragment of the message)
BAD = [
    ("unknown-param-field", _rename(["blocks", "@pid", "params", "kp", "upper"], "uper"),
     f"{B['pid']}.params.kp.uper", "unknown key (did you mean 'upper'?)"),
    ("unknown-param-name", _rename(["blocks", "@pid", "params", "kp"], "kpp"),
     f"{B['pid']}.params.kpp", "unknown key (did you mean 'kp'?)"),
    ("unknown-grid-key", _rename(["grid", "n_log"], "n_logs"),
     "grid.n_logs", "unknown key (did you mean 'n_log'?)"),
    ("bool-for-number", _set(["requirements", "margins", "pm_deg"], True),
     "requirements.margins.pm_deg", "is True (expected a number)"),
    ("string-for-table", _set(["solver"], "fast"), "solver", "(expected a table)"),
    ("table-for-number", _set(["requirements", "rolloff", "min_db"], {"db": 6.0}),
     "requirements.rolloff.min_db", "(expected a number)"),
    ("string-for-band", _set(["requirements", "rolloff", "band_hz"], "10-16"),
     "requirements.rolloff.band_hz", "(expected a non-empty list of numbers)"),
    ("zero-frequency", _set(["blocks", "@dipole1", "params", "f_zero_hz", "lower"], 0.0),
     f"{B['dipole1']}.params.f_zero_hz", "not positive"),
    ("negative-target", _set(["requirements", "bandwidth", "target_hz"], -1.5),
     "requirements.bandwidth.target_hz", "(expected a positive number)"),
    ("nan-init", _set(["blocks", "@notch", "params", "zeta_pole", "init"], math.nan),
     f"{B['notch']}.params.zeta_pole.init", "(expected a finite number)"),
    ("inf-upper", _set(["blocks", "@pid", "params", "kd", "upper"], math.inf),
     f"{B['pid']}.params.kd.upper", "(expected a finite number)"),
    ("param-upper-at-nyquist", _set(["blocks", "@notch", "params", "f_pole_hz", "upper"], 20.0),
     f"{B['notch']}.params.f_pole_hz", "at or above the 20 Hz Nyquist"),
    ("fixed-pole-above-nyquist", _set(["blocks", "@dipole2", "params", "f_pole_hz"], 25.0),
     f"{B['dipole2']}.params.f_pole_hz", "at or above the 20 Hz Nyquist"),
    ("attenuation-at-nyquist", _set(["requirements", "attenuation", "f_hz"], [0.12, 20.0]),
     "requirements.attenuation.f_hz", "at or above the 20 Hz Nyquist"),
    ("lower-above-upper", _set(["blocks", "@dipole1", "params", "zeta_zero"],
                               {"init": 0.3, "lower": 2.0, "upper": 1.5}),
     f"{B['dipole1']}.params.zeta_zero.lower", "above upper"),
    ("init-below-lower", _set(["blocks", "@rolloff", "params", "f_hz", "init"], 1.0),
     f"{B['rolloff']}.params.f_hz.init", "outside"),
    ("empty-band", _set(["requirements", "rolloff", "band_hz"], [10.0, 10.0]),
     "requirements.rolloff.band_hz", "empty or reversed"),
    ("band-of-one", _set(["requirements", "rolloff", "band_hz"], [10.0]),
     "requirements.rolloff.band_hz", "(expected 2)"),
    ("pm-90", _set(["requirements", "margins", "pm_deg"], 90.0),
     "requirements.margins.pm_deg", "is 90.0"),
    ("no-blocks", _set(["blocks"], None), "blocks", "missing or empty"),
    ("no-requirements", _set(["requirements"], {}), "requirements", "empty"),
    ("requirement-without-type", _set(["requirements", "margins", "type"], None),
     "requirements.margins.type", "missing"),
    ("unknown-requirement-type", _set(["requirements", "margins", "type"], "margin"),
     "requirements.margins.type", "(expected one of"),
    ("zero-starts", _set(["solver", "starts"], 0), "solver.starts", "(expected >= 1)"),
]


def _bad_spec(tmp_path: Path, edit) -> Path:
    d = shipped("hinf")
    edit(d)
    spec = tmp_path / "bad.toml"
    spec.write_text(toml_dumps(d))
    return spec


@pytest.mark.parametrize("case,edit,key,fragment", BAD, ids=[c[0] for c in BAD])
def test_bad_spec_is_one_line_file_key_what_expected(tmp_path, case, edit, key, fragment):
    """In-process, every case: ``FILE: KEY: what is wrong (expected ...)``."""
    spec = _bad_spec(tmp_path, edit)
    with pytest.raises(SpecError) as e:
        load_spec(spec)
    msg = str(e.value)
    assert msg.startswith(f"{spec}: {key}: ") and fragment in msg, msg
    assert re.fullmatch(rf"{re.escape(str(spec))}: \S+: .+\((expected|did you mean) .+\)", msg)


# through the CLI: one case of each kind (the CLI path is the same for every SpecError)
CLI_CASES = ["unknown-param-field", "table-for-number", "zero-frequency", "nan-init",
             "fixed-pole-above-nyquist", "lower-above-upper", "empty-band", "pm-90", "no-blocks"]


@pytest.mark.parametrize("case,edit,key,fragment", [c for c in BAD if c[0] in CLI_CASES],
                         ids=CLI_CASES)
def test_bad_spec_exits_2_one_line_default_results_untouched(tmp_path, case, edit, key, fragment):
    spec = _bad_spec(tmp_path, edit)
    with pytest.raises(SpecError):  # in-process first: an accepted spec would start a tune
        load_spec(spec)
    for name in ("hinf", "bad"):  # the spec's name, and the file's stem
        fake_results(tmp_path / "results" / name)
    before = snapshot(tmp_path / "results")
    p = cli(["tune", spec, "--quiet"], cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    line = one_line(p.stderr)
    assert line.startswith(f"{spec}: {key}: "), line
    assert fragment in line
    assert snapshot(tmp_path / "results") == before
    assert leftovers(tmp_path / "results") == []


def test_bad_spec_with_out_leaves_that_folder_untouched(tmp_path):
    spec = _bad_spec(tmp_path, _set(["requirements", "rolloff", "band_hz"], [16.0, 10.0, 12.0]))
    out = tmp_path / "out"
    before = committed_results(out)
    p = cli(["tune", spec, "--out", out, "--seed", "3"], cwd=tmp_path)
    assert p.returncode == 2
    assert one_line(p.stderr).startswith(f"{spec}: requirements.rolloff.band_hz: ")
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []
    assert not (tmp_path / "results").exists()


def _missing(tmp_path):
    return tmp_path / "nope.toml", "(file): not found"


def _directory(tmp_path):  # unreadable (root can read a chmod 000 file; nobody reads a folder)
    (tmp_path / "dir.toml").mkdir()
    return tmp_path / "dir.toml", "(file): is not a regular file"


def _not_toml(tmp_path):
    (tmp_path / "x.toml").write_text((SPECS / "hinf.toml").read_text()[:700] + "\nkp = {init = \n")
    return tmp_path / "x.toml", "(file): not valid TOML"


def _not_utf8(tmp_path):
    text = (SPECS / "hinf.toml").read_bytes()
    (tmp_path / "x.toml").write_bytes(text[:300] + b"\xc3\x28\xff" + text[300:])
    return tmp_path / "x.toml", "(file): not UTF-8"


def _empty(tmp_path):
    (tmp_path / "x.toml").write_text("")
    return tmp_path / "x.toml", "blocks: missing or empty"


def _nul_bytes(tmp_path):
    (tmp_path / "x.toml").write_bytes(b"\x00\x01\x02name = 3\n")
    return tmp_path / "x.toml", "(file): not valid TOML"


FILE_CASES = [_missing, _directory, _not_toml, _not_utf8, _empty, _nul_bytes]


@pytest.mark.parametrize("make", FILE_CASES, ids=[f.__name__[1:] for f in FILE_CASES])
def test_bad_file_is_one_line_spec_error(tmp_path, make):
    spec, fragment = make(tmp_path)
    with pytest.raises(SpecError) as e:
        load_spec(spec)
    assert str(e.value).startswith(f"{spec}: {fragment}") and "\n" not in str(e.value)


@pytest.mark.parametrize("make", FILE_CASES[:4], ids=[f.__name__[1:] for f in FILE_CASES[:4]])
def test_bad_file_exits_2_one_line_results_untouched(tmp_path, make):
    spec, fragment = make(tmp_path)
    out = tmp_path / "out"
    before = fake_results(out)
    p = cli(["tune", spec, "--out", out], cwd=tmp_path)
    assert p.returncode == 2, p.stderr
    assert one_line(p.stderr).startswith(f"{spec}: {fragment}")
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []
    assert not (tmp_path / "results").exists()


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a chmod 000 file: it would start a tune")
def test_unreadable_file_exits_2(tmp_path):
    spec = tmp_path / "x.toml"
    spec.write_text((SPECS / "hinf.toml").read_text())
    spec.chmod(0)
    p = cli(["tune", spec, "--out", tmp_path / "out"], cwd=tmp_path)
    assert p.returncode == 2
    assert one_line(p.stderr).startswith(f"{spec}: (file): cannot be read")


@pytest.mark.parametrize("make", [_not_toml, _nul_bytes], ids=["not_toml", "nul_bytes"])
def test_not_toml_message_says_what_was_expected(tmp_path, make):
    spec, _ = make(tmp_path)
    with pytest.raises(SpecError) as e:
        load_spec(spec)
    assert "(expected " in str(e.value), str(e.value)


def test_negative_seed_is_bad_input_not_a_crash(tmp_path):
    """``--seed -1``: exit 2 with one line, before any solving (the spec says seed >= 0)."""
    spec = tmp_path / "hinf.toml"
    spec.write_text((SPECS / "hinf.toml").read_text())
    out = tmp_path / "out"
    before = fake_results(out)
    p = cli(["tune", spec, "--seed", "-1", "--out", out], cwd=tmp_path, timeout=120)
    assert p.returncode == 2, p.stderr[-2000:]
    assert "seed" in one_line(p.stderr)
    assert snapshot(out) == before


# --------------------------------------------------------------------------
# exit 2: contract cases an accepting loader would turn into a tune, so in-process
# --------------------------------------------------------------------------

def _parse(d: dict) -> str:
    with pytest.raises(SpecError) as e:
        parse_spec(toml_dumps(d), "specs/x.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("specs/x.toml: ")
    return msg


@pytest.mark.parametrize("req,key,value", [
    ("bandwidth", "target_hz", 20.0),
    ("bandwidth", "f_top_hz", 20.0),
    ("integral", "f_hz", 20.0),
], ids=["bandwidth.target_hz", "bandwidth.f_top_hz", "low_frequency_gain.f_hz"])
def test_requirement_frequency_at_nyquist_is_rejected(req, key, value):
    """'At or above the 20 Hz Nyquist frequency' is an error: exactly 20 Hz included."""
    d = shipped("hinf")
    d["requirements"][req][key] = value
    assert f"requirements.{req}.{key}: " in _parse(d)


def test_rolloff_band_beyond_nyquist_is_rejected():
    d = shipped("hinf")
    d["requirements"]["rolloff"]["band_hz"] = [10.0, 30.0]
    assert "requirements.rolloff.band_hz: " in _parse(d)


def test_bandwidth_window_below_zero_rejected_also_with_default_tol():
    """target 0.03 Hz with the default tol 0.05 Hz: the window reaches below 0 Hz."""
    d = shipped("hinf")
    d["requirements"]["bandwidth"]["target_hz"] = 0.03
    del d["requirements"]["bandwidth"]["tol_hz"]
    assert "requirements.bandwidth." in _parse(d)
    d["requirements"]["bandwidth"]["tol_hz"] = 0.05  # the same window, stated: already caught
    assert "requirements.bandwidth.tol_hz: " in _parse(d)


def test_bandwidth_f_top_below_window_is_contradictory():
    """f_top_hz at or below target + tol leaves the 'no crossing above' half empty."""
    d = shipped("hinf")
    d["requirements"]["bandwidth"].update(target_hz=1.5, tol_hz=0.05, f_top_hz=1.0)
    assert "requirements.bandwidth." in _parse(d)


def test_huge_integer_is_a_spec_error_not_an_overflow():
    d = shipped("hinf")
    d["requirements"]["margins"]["gm_db"] = 10 ** 400  # valid TOML; no float holds it
    assert "requirements.margins.gm_db: " in _parse(d)


def test_block_label_with_a_dot_is_rejected_or_works():
    """Parameter names are '<label>.<param>': a dotted label must not break the controller."""
    d = shipped("hinf")
    block(d, "pid")["label"] = "pid.x"
    try:
        spec = parse_spec(toml_dumps(d), "specs/x.toml")
    except SpecError as e:
        assert str(e).startswith("specs/x.toml: blocks[")
        return
    spec.controller().response(2j * np.pi * np.array([0.1, 1.0]))


def test_key_with_a_newline_still_gives_one_line():
    d = shipped("hinf")
    d["requirements"]["margins"]["pm\ndeg"] = 3.0
    msg = str(pytest.raises(SpecError, parse_spec, toml_dumps(d), "specs/x.toml").value)
    assert "\n" not in msg and "\r" not in msg, repr(msg)


@pytest.mark.parametrize("name", ["", ".", "..", "../escape", "a/b", "/abs"])
def test_spec_name_must_be_a_folder_name(name):
    """The default output is results/<name>/: '' would swap out results/ itself."""
    d = shipped("hinf")
    d["name"] = name
    assert "specs/x.toml: name: " in _parse(d)


# --------------------------------------------------------------------------
# atomic_dir: the swap that protects existing results (in-process, no solver)
# --------------------------------------------------------------------------

@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_atomic_dir_failure_leaves_target_as_it_was(tmp_path, exc):
    target = tmp_path / "res"
    before = fake_results(target)
    with pytest.raises(exc), atomic_dir(target) as tmp:
        (tmp / "design.json").write_text("{}")
        raise exc
    assert snapshot(target) == before
    assert leftovers(tmp_path) == []


def test_atomic_dir_success_replaces_target_whole(tmp_path):
    target = tmp_path / "res"
    fake_results(target)
    with atomic_dir(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".tmp-")
        (tmp / "design.json").write_text("{}\n")
    assert snapshot(target) == {"design.json": b"{}\n"}
    assert target.stat().st_mode & 0o777 == 0o755
    assert leftovers(tmp_path) == []


def test_atomic_dir_interrupted_mid_swap_puts_old_back(tmp_path, monkeypatch):
    target = tmp_path / "res"
    before = fake_results(target)
    real, calls = os.replace, []

    def replace(a, b):
        calls.append((a, b))
        if len(calls) == 2:  # old moved aside; now the new one would go in
            raise KeyboardInterrupt
        return real(a, b)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt), atomic_dir(target) as tmp:
        (tmp / "design.json").write_text("{}")
    monkeypatch.undo()
    assert snapshot(target) == before
    assert leftovers(tmp_path) == []


# --------------------------------------------------------------------------
# exit 0 and determinism (solver: slow)
# --------------------------------------------------------------------------

QUICK = {"starts": 2, "refine_rounds": 0, "max_iter": 100, "perturb": 0.05}


@pytest.fixture(scope="module")
def twice(tmp_path_factory):
    """The same quick spec and seed tuned twice: default folder, then --out."""
    base = tmp_path_factory.mktemp("twice")
    spec = base / "q.toml"
    spec.write_text(toml_dumps(quick(**QUICK)))
    # an older results folder of the tool's own, from before the marker: its design.json
    # carries the keys hsttune writes, its figure one of hsttune's names (a folder with any
    # other JSON or picture is a user's: tested in test_results_folders)
    stale = base / "results" / "quick"
    stale.mkdir(parents=True)
    (stale / "design.json").write_text('{"spec": {"name": "quick"}, "parameters": {}, '
                                       '"controller": {}, "metrics": {}}\n')
    (stale / "report.md").write_text("# the previous report\n")
    (stale / "nichols.png").write_bytes(bytes(range(256)))
    a = cli(["tune", spec, "--seed", "7", "--quiet"], cwd=base)
    b = cli(["tune", spec, "--seed", "7", "--quiet", "--out", base / "b"], cwd=base)
    return base, a, b


@pytest.mark.slow
def test_tune_exit_0_writes_default_folder_and_replaces_the_old(twice):
    base, a, _ = twice
    assert a.returncode == 0, a.stderr[-3000:]
    assert "Traceback" not in a.stderr
    out = base / "results" / "quick"
    names = {p.name for p in out.iterdir()}
    assert {"design.json", "report.md"} <= names
    assert any(n.endswith(".png") for n in names)
    # the tool's old outputs were swapped out, not merged
    assert (out / "nichols.png").read_bytes() != bytes(range(256))
    assert (out / "report.md").read_text() != "# the previous report\n"
    assert leftovers(base / "results") == []
    d = json.loads((out / "design.json").read_text())
    assert d["success"] is True and d["spec"]["name"] == "quick"
    assert d["solver"]["seed"] == 7 and d["solver"]["starts_tried"] == 2
    assert len(d["starts"]) == 2 and d["starts"][0]["validated"]
    assert all(v["met"] for v in d["requirements"].values() if v["hard"])
    assert not (base / "results" / "q").exists()  # named by the spec's name, not the file


@pytest.mark.slow
def test_same_spec_and_seed_give_the_same_design_json(twice):
    base, a, b = twice
    assert a.returncode == 0 and b.returncode == 0, b.stderr[-3000:]
    # design.json holds no timings: the same spec and seed write the same bytes
    assert ((base / "results" / "quick" / "design.json").read_bytes()
            == (base / "b" / "design.json").read_bytes())
    for d in (base / "results" / "quick", base / "b"):
        timings = json.loads((d / "timings.json").read_text())
        assert all(timings[k] >= 0 for k in TIMING)
        assert not set(TIMING) & set(json.loads((d / "design.json").read_text())["solver"])
    assert leftovers(base) == []


# --------------------------------------------------------------------------
# exit 1: infeasible (slow)
# --------------------------------------------------------------------------

@pytest.mark.slow
def test_infeasible_exit_1_names_the_requirement_and_keeps_results(tmp_path):
    d = quick(starts=1, refine_rounds=1, max_iter=100)
    d["requirements"]["rolloff"]["min_db"] = 80.0  # 80 dB over 10-16 Hz: out of reach
    spec = tmp_path / "impossible.toml"
    spec.write_text(toml_dumps(d))
    out = tmp_path / "out"
    before = committed_results(out)
    fake_results(tmp_path / "results" / "quick")
    before_default = snapshot(tmp_path / "results")
    p = cli(["tune", spec, "--out", out, "--quiet"], cwd=tmp_path)
    assert p.returncode == 1, p.stderr[-3000:]
    text = p.stdout + p.stderr
    assert "Traceback" not in text
    rows = {ln.split()[0]: ln for ln in text.splitlines() if ln.startswith("  ") and ln.split()}
    for name in d["requirements"]:  # a row of best slack per requirement
        assert name in rows, text
    assert rows["rolloff"].split()[1] == "NO"
    assert re.search(r"-\d+(\.\d+)? dB\s+1\d(\.\d+)? Hz", rows["rolloff"]), rows["rolloff"]
    hint = [ln for ln in text.splitlines() if "hint" in ln]
    assert hint and "'rolloff'" in hint[0]
    assert snapshot(out) == before
    assert snapshot(tmp_path / "results") == before_default
    assert leftovers(tmp_path) == []


# --------------------------------------------------------------------------
# solver faults are counted per start; the run goes on (in-process, slow)
# --------------------------------------------------------------------------

def _faulty_solvers(monkeypatch, plan):
    """Wrap every built NLP solver: call n returns ``plan(n, solver, kwargs)``.

    ``plan`` returns a solution dict, or a (solution, stats) pair to fake the
    solver's stats as well.
    """
    from hsttune.solve import tuner as tuner

    # the plan numbers the calls of this process: no start runs ahead on a child
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    real_get, calls = tuner.Problem.get, []

    def get(self, merged_hz=()):
        built = real_get(self, merged_hz)

        class Wrapped:
            faked = None

            def __init__(self, solver):
                self.solver = solver

            def __call__(self, **kw):
                calls.append(1)
                out = plan(len(calls), self.solver, kw)
                self.faked = out[1] if isinstance(out, tuple) else None
                return out[0] if isinstance(out, tuple) else out

            def stats(self):
                return self.faked if self.faked is not None else self.solver.stats()

        return dataclasses.replace(built, cold=Wrapped(built.cold), warm=Wrapped(built.warm),
                                   sqp=None)  # the Ipopt path: its faults are the test

    monkeypatch.setattr(tuner.Problem, "get", get)
    return calls


IPOPT_ERROR = ("Error in Function::call for 'hsttune' [IpoptInterface] at "
               ".../casadi/core/function.cpp:1458:\n.../casadi/core/nlpsol.cpp: failed")


@pytest.mark.slow
def test_faults_are_caught_per_start_and_counted(monkeypatch):
    from hsttune.solve.tuner import tune
    from hsttune.show.tunereport import design_json

    def plan(n, solver, kw):
        if n == 1:
            raise RuntimeError(IPOPT_ERROR)
        if n == 2:
            return {"x": kw["x0"] * np.nan}, {"return_status": "Solve_Succeeded", "iter_count": 7}
        return solver(**kw)

    calls = _faulty_solvers(monkeypatch, plan)
    spec = parse_spec(toml_dumps(quick(starts=3, refine_rounds=0, max_iter=100, perturb=0.05)),
                      "q.toml")
    r = tune(spec, seed=0)
    assert len(r.starts) == 3 and len(calls) >= 3  # every start was tried (a flown
    # correction may re-solve the third)
    assert [s.status for s in r.starts][:2] == ["fault", "fault"]
    assert r.starts[0].fault == IPOPT_ERROR.splitlines()[0][:200]
    assert "NaN" in r.starts[1].fault
    assert r.starts[2].status != "fault" and r.starts[2].iterations > 0
    assert r.stats["starts_faulted"] == 2 and r.stats["starts_tried"] == 3
    assert r.success and r.starts[2].validated  # the run went on and found a design
    d = design_json(r)
    json.dumps(d, allow_nan=False)  # NaN objectives of faulted starts are written as null
    assert [s["status"] for s in d["starts"]] == ["fault", "fault", r.starts[2].status]


@pytest.mark.slow
def test_all_starts_faulted_is_infeasible_and_says_so(monkeypatch):
    from hsttune.solve.tuner import tune

    def plan(n, solver, kw):
        raise RuntimeError(IPOPT_ERROR)

    _faulty_solvers(monkeypatch, plan)
    spec = parse_spec(toml_dumps(quick(starts=2, refine_rounds=0)), "q.toml")
    r = tune(spec, seed=0)
    assert not r.success and r.stats["starts_faulted"] == 2
    assert "fault" in r.summary().lower(), r.summary()


def test_keyboard_interrupt_in_a_solve_is_not_a_fault(monkeypatch):
    from hsttune.solve.tuner import tune

    def plan(n, solver, kw):
        raise KeyboardInterrupt

    _faulty_solvers(monkeypatch, plan)
    spec = parse_spec(toml_dumps(quick(starts=2, refine_rounds=0)), "q.toml")
    with pytest.raises(KeyboardInterrupt):
        tune(spec, seed=0)


# --------------------------------------------------------------------------
# exit 130: SIGINT / SIGTERM (slow)
# --------------------------------------------------------------------------

def _interruptible(tmp_path, **solver):
    spec = tmp_path / "run.toml"
    spec.write_text(toml_dumps(quick(new_name="run", **solver)))
    out = tmp_path / "out"
    return spec, out, committed_results(out)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_after_2_s_exits_130_and_keeps_results(tmp_path, sig):
    # a workload that really runs for many seconds: the shipped hinf tune alone now ends in
    # about 2 s, so 40 starts with no early stop (agree = 0), ~10-20 s
    spec, out, before = _interruptible(tmp_path, starts=40, agree=0)
    p = subprocess.Popen([sys.executable, "-m", "hsttune", "tune", str(spec), "--out", out,
                          "--quiet"],
                         cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, preexec_fn=_default_signals)
    time.sleep(2.0)
    assert p.poll() is None, "the tune ended before it could be interrupted"
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-3000:]
    assert one_line(err).startswith(INTERRUPTED)
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []
    assert not (tmp_path / "results").exists()


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (Linux /proc)."""
    out, todo = set(), [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(k) for k in (task / "children").read_text().split()]
            except OSError:
                continue
            out.update(kids)
            todo += kids
    return out


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_signal_to_the_tune_alone_ends_its_forked_processes(tmp_path, sig):
    """A signal to the ``hsttune tune`` process only (not its group): the start running
    ahead on a child (solve/ahead.py) and the figure helper end with it.  SIGTERM: exit
    130, the results as they were; SIGKILL (no handler runs): the children still end."""
    spec, out, before = _interruptible(tmp_path, starts=40, agree=0)
    env = dict(_env(), HSTTUNE_WORKERS="2")
    p = subprocess.Popen([sys.executable, "-m", "hsttune", "tune", str(spec), "--out", out,
                          "--quiet"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    kids: set[int] = set()
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end and p.poll() is None and len(kids) < 2:
        kids |= _descendants(p.pid)  # the helper, then a start's child
        time.sleep(0.05)
    assert p.poll() is None and len(kids) >= 2, f"no forked processes seen: {kids}"
    kids |= _descendants(p.pid)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == (130 if sig == signal.SIGTERM else -signal.SIGKILL), err[-3000:]
    if sig == signal.SIGTERM:
        assert snapshot(out) == before
    time.sleep(0.5)
    assert not [k for k in kids if alive(k)], "forked processes outlived the tune"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_an_interrupted_pareto_leaves_no_worker_behind(tmp_path):
    """`hsttune pareto` solves its sweeps on pool workers (judge.parallel.fork_map).  On
    Ctrl-C the parent ends them with SIGTERM, which the CLI's handler, inherited, caught:
    two workers lived on, waiting forever on the pool's queue and holding the pipes (an
    interrupted `hsttune pareto ... | cat` never ended).  Now they end with the run."""
    env = dict(_env(), HSTTUNE_WORKERS="2")
    p = subprocess.Popen([sys.executable, "-m", "hsttune", "pareto",
                          str(ROOT / "specs" / "classical.toml"), "--out", tmp_path / "out",
                          "--quiet"], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, preexec_fn=_default_signals)
    # the shared anchor's multi-start first (its starts on forked children, ~2 s), then
    # the sweeps' lanes on the pool (~20 s in all): at 6 s the pool's workers are solving
    kids: set[int] = set()
    t_lanes = time.monotonic() + 6.0
    while time.monotonic() < t_lanes and p.poll() is None:
        kids |= _descendants(p.pid)
        time.sleep(0.05)
    workers = _descendants(p.pid)
    assert p.poll() is None and len(workers) >= 2, f"no workers seen: {workers}"
    kids |= workers
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err[-3000:]
    t_end = time.monotonic() + 10
    while time.monotonic() < t_end and [k for k in kids if alive(k)]:
        time.sleep(0.1)
    assert not [k for k in kids if alive(k)], "workers outlived the interrupted pareto"
    assert not (tmp_path / "out").exists() and leftovers(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_during_an_ipopt_solve_exits_130_and_keeps_results(tmp_path, sig):
    """Signal while Ipopt runs (after start 1 reports): the run must stop, not go on.

    stderr is a terminal, so the CLI renders ``[i/n] start i: ...`` progress; the signal
    is sent 0.5 s after the first report, inside start 2's solve.  The starts run in this
    process (``HSTTUNE_WORKERS=1``: on forked children the signal reaches a parent that
    waits, not a solve), on Ipopt alone without the stabilization phase
    (``sqp_first = false``, ``stabilize = false``): a start is then ~2.5 s, over 90 % of
    it Ipopt's (measured on hinf, 4 starts), where the SQP-first start took ~0.3 s.
    With ``solving()`` dropping a signal recorded during a solve, this test fails (the
    tune goes on to its 40th start).
    """
    spec, out, before = _interruptible(tmp_path, starts=40, agree=0, refine_rounds=0,
                                       max_iter=300, sqp_first=False, stabilize=False)
    master, slave = os.openpty()
    p = subprocess.Popen([sys.executable, "-m", "hsttune", "tune", str(spec), "--out", out],
                         cwd=tmp_path, env=dict(_env(), HSTTUNE_WORKERS="1"),
                         stdin=subprocess.DEVNULL,
                         stdout=subprocess.PIPE, stderr=slave, preexec_fn=_default_signals)
    os.close(slave)
    buf, sent, t_end = b"", None, time.monotonic() + 180
    try:
        while time.monotonic() < t_end:
            if sent is None and b"start 1:" in buf:
                time.sleep(0.5)
                p.send_signal(sig)
                sent = time.monotonic()
            if not select.select([master], [], [], 0.5)[0]:
                if p.poll() is not None:
                    break
                continue
            try:
                chunk = os.read(master, 4096)
            except OSError:  # EIO: the child closed the terminal
                break
            if not chunk:
                break
            buf += chunk
        p.communicate(timeout=120)
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
    text = buf.decode(errors="replace")
    assert sent is not None, f"no progress report seen:\n{text}"
    assert p.returncode == 130, f"exit {p.returncode} after the signal:\n{text}"
    # the progress renderer's lines (hsttune.show.progress) start with their scope
    own = [ln.strip() for ln in re.split(r"[\r\n]+", text)
           if ln.strip() and not ln.startswith("tune ")]
    assert len(own) == 1 and own[0].startswith(INTERRUPTED), own  # one line, no traceback
    assert snapshot(out) == before
    assert leftovers(tmp_path) == []


def test_analyze_refuses_to_replace_a_foreign_folder(tmp_path, capsys):
    """`hsttune analyze --out` checks its target like tune and pareto do:
    exit 2 with one line, the folder untouched."""
    from hsttune.show.cli import main

    (tmp_path / "notes.txt").write_text("mine")
    assert main(["analyze", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not an analyze results folder" in err[0]
    assert "metrics.json" in err[0]
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_figures_drawn_on_workers_are_the_bytes_drawn_in_process(tmp_path, monkeypatch):
    """write_figures draws each figure on its own forked worker: the PNG files are
    byte for byte those of the sequential drawing (the published designs' loops)."""
    from hsttune.model.designs import published
    from hsttune.model.loop import Loop
    from hsttune.show.report import write_figures

    loops = {n: Loop.of(published(n), "paper") for n in ("original", "classical")}
    out = {}
    for n in ("1", "2"):
        monkeypatch.setenv("HSTTUNE_WORKERS", n)
        (tmp_path / n).mkdir()
        names = write_figures(loops, tmp_path / n)
        out[n] = {f: (tmp_path / n / f).read_bytes() for f in names}
    assert len(out["1"]) == 4 and all(len(b) > 10_000 for b in out["1"].values())
    assert out["1"] == out["2"]


@pytest.mark.parametrize("args,msg", [
    (["tune"], "hsttune tune: the following arguments are required: spec"),
    (["frobnicate"], "hsttune: argument COMMAND: invalid choice: 'frobnicate'"),
    (["tune", "x.toml", "--seed", "abc"], "hsttune tune: argument --seed: invalid int value"),
])
def test_bad_arguments_are_one_line_and_exit_2(args, msg, capsys):
    """argparse printed its usage line before the error: two lines, where every other
    bad input is one."""
    from hsttune.show.cli import main

    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(msg) and err[0].endswith("--help)"), err


def test_tune_warns_of_a_broken_pareto_section(tmp_path):
    """The tune does not use [pareto], and a broken one was reported only by `hsttune
    pareto`, runs later: the tune now says it in one warning line and goes on."""
    d = quick(**dict(QUICK, starts=1))
    d["pareto"] = {"sweeps": {"x": {"title": "x", "bound": "margins.pm_dg",
                                    "values": [20.0, 25.0],
                                    "x": {"metric": "ms_db", "better": "lower"},
                                    "y": {"metric": "pm_deg", "better": "higher"}}}}
    spec = tmp_path / "p.toml"
    spec.write_text(toml_dumps(d))
    p = cli(["tune", spec, "--out", tmp_path / "out", "--quiet"], cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-2000:]
    warn = [ln for ln in p.stderr.splitlines() if ln.startswith("warning: ")]
    assert len(warn) == 1 and "pareto.sweeps.x.bound" in warn[0], p.stderr
    assert warn[0].endswith("(hsttune pareto will refuse it; this tune goes on)")
