"""One results-folder contract for tune, pareto, synth and analyze (hsttune.show.outputs).

Each test is a defect found by a hostile run: it failed before the contract and
passes with it.  hsttune writes only inside a folder it owns (marker
``.hsttune.json`` with a manifest), refuses anything else with exit 2 and one
line ``PATH: --out: ... (expected ...)`` before any solving, locks the folder,
resolves links deliberately, cleans what killed runs left, and never says
"left as it was" after the swap.  Nothing here writes into the repository's
own results/: every ``--out`` is under ``tmp_path``.
"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from test_cli import QUICK, leftovers, quick, snapshot
from tomltext import toml_dumps
from hsttune.show import outputs, synth as synth_show
from hsttune.show.cli import main
from hsttune.show.outputs import MARKER, OutError, preflight, results_dir

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
INTERRUPTED = "hsttune: interrupted"


def env() -> dict:
    e = dict(os.environ, MPLBACKEND="Agg")
    e["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [e.get("PYTHONPATH")])])
    return e


def one_line(text: str) -> str:
    assert "Traceback" not in text, text
    lines = text.strip("\n").split("\n")
    assert len(lines) == 1, text
    return lines[0]


def refused(capsys, out) -> str:
    """The one stderr line of an exit-2 refusal of ``out``."""
    line = one_line(capsys.readouterr().err)
    assert line.startswith(f"{out}: --out: ") and "(expected " in line, line
    return line


def marker(folder: Path) -> dict:
    return json.loads((folder / MARKER).read_text())


def copy_committed(name: str, dst: Path) -> dict:
    shutil.copytree(RESULTS / name, dst)
    return snapshot(dst)


@pytest.fixture(scope="module")
def synth_folder(tmp_path_factory):
    """One `hsttune synth` results folder (no figures), copied by the tests that need one."""
    out = tmp_path_factory.mktemp("synth") / "hinf-synthesis"
    assert synth_show.run_cli("hinf", out, figures=False) == 0
    return out


@pytest.fixture
def synth_copy(synth_folder, tmp_path):
    out = tmp_path / "syn"
    shutil.copytree(synth_folder, out)
    return out


@pytest.fixture
def no_solve(monkeypatch):
    """Any tune or synthesis from here on fails the test: the refusal must come first."""
    def boom(*a, **k):
        raise AssertionError("solved before --out was checked")

    import hsttune.solve.sweeps as sweeps  # imported now, it binds the real tune
    import hsttune.solve.tuner as tuner

    monkeypatch.setattr(tuner, "tune", boom)
    monkeypatch.setattr(sweeps, "tune", boom)  # pareto's
    monkeypatch.setattr(synth_show, "synthesize", boom)


def quick_spec(path: Path, name="quick") -> Path:
    path.write_text(toml_dumps(quick(new_name=name, **dict(QUICK, starts=1))))
    return path


# ---- synth never checked --out: any folder was replaced whole -------------------

def test_synth_refuses_a_folder_it_does_not_own(tmp_path, capsys, no_solve):
    out = tmp_path / "mine"
    (out / "sub").mkdir(parents=True)
    (out / "notes.txt").write_text("my notes")
    (out / "sub" / "plot.png").write_bytes(b"\x89PNG mine")
    before = snapshot(out)
    assert main(["synth", "hinf", "--out", str(out)]) == 2
    assert "notes.txt" in refused(capsys, out)
    assert snapshot(out) == before and leftovers(tmp_path) == []


# ---- tune replaced results of another kind ------------------------------------------

@pytest.mark.parametrize("how", ["committed", "marked"])
def test_tune_refuses_a_synth_folder_of_its_name(tmp_path, capsys, monkeypatch, synth_folder,
                                                 how, no_solve):
    """A spec named hinf-synthesis must not overwrite results/hinf-synthesis/."""
    out = tmp_path / "results" / "hinf-synthesis"
    if how == "committed":  # written before the marker existed
        before = copy_committed("hinf-synthesis", out)
    else:
        shutil.copytree(synth_folder, out)
        before = snapshot(out)
    quick_spec(tmp_path / "q.toml", name="hinf-synthesis")
    monkeypatch.chdir(tmp_path)
    assert main(["tune", "q.toml", "--quiet"]) == 2
    assert "hsttune synth" in refused(capsys, Path("results") / "hinf-synthesis")
    assert snapshot(out) == before


def test_synth_refuses_a_tune_folder(tmp_path, capsys, no_solve):
    out = tmp_path / "hinf"
    before = copy_committed("hinf", out)
    assert main(["synth", "hinf", "--out", str(out)]) == 2
    assert "hsttune tune" in refused(capsys, out)
    assert snapshot(out) == before


# ---- files the tool did not write were deleted with the folder ----------------------

def test_the_spec_inside_the_results_folder_is_not_deleted(tmp_path, capsys, no_solve):
    """``hsttune tune results/x/spec.toml --out results/x``: refused, before the solve."""
    out = tmp_path / "x"
    copy_committed("hinf", out)
    spec = quick_spec(out / "spec.toml")
    before = snapshot(out)
    assert main(["tune", str(spec), "--out", str(out), "--quiet"]) == 2
    assert "spec.toml" in refused(capsys, out)
    assert snapshot(out) == before


def test_user_files_in_a_marked_folder_are_kept(synth_copy, capsys, no_solve):
    (synth_copy / "notes.txt").write_text("mine")
    (synth_copy / "figs").mkdir()
    (synth_copy / "figs" / "design.json").write_text("{}")
    before = snapshot(synth_copy)
    assert synth_show.run_cli("hinf", synth_copy, figures=False) == 2
    line = refused(capsys, synth_copy)
    assert "notes.txt" in line and "figs/" in line
    assert snapshot(synth_copy) == before


def test_a_file_added_during_the_solve_is_kept(synth_copy, capsys, monkeypatch):
    """The folder is checked again under the lock, just before the swap."""
    real = synth_show.synthesize

    def synthesize(*a, **k):
        (synth_copy / "notes.txt").write_text("written while it solved")
        return real(*a, **k)

    monkeypatch.setattr(synth_show, "synthesize", synthesize)
    design = (synth_copy / "design.json").read_bytes()
    assert synth_show.run_cli("hinf", synth_copy, figures=False) == 2
    assert "notes.txt" in refused(capsys, synth_copy)
    assert (synth_copy / "notes.txt").read_text() == "written while it solved"
    assert (synth_copy / "design.json").read_bytes() == design
    assert leftovers(synth_copy.parent) == []


# ---- interrupts after the commit point; temporary names ---------------------------

def test_sigterm_while_the_old_folder_is_deleted_says_what_was_written(synth_copy, capsys,
                                                                       monkeypatch):
    real = shutil.rmtree

    def rmtree(path, *a, **k):
        if Path(path).name.startswith(".tmp-old-"):  # the swap is done: old folder aside
            os.kill(os.getpid(), signal.SIGTERM)
        return real(path, *a, **k)

    monkeypatch.setattr(shutil, "rmtree", rmtree)
    (synth_copy / "design.json").write_text('{"old": true}')
    assert main(["synth", "hinf", "--out", str(synth_copy)]) == 130
    line = one_line(capsys.readouterr().err)
    assert line.startswith(INTERRUPTED) and "left as" not in line, line
    assert "already written" in line
    assert "synthesis" in json.loads((synth_copy / "design.json").read_text())  # the new one
    assert marker(synth_copy)["kind"] == "synth"
    assert leftovers(synth_copy.parent) == []


def test_a_reused_pid_does_not_collide_with_a_killed_runs_folder(synth_copy, capsys):
    """A killed run of the old code left .tmp-old-<name>-<pid>; this process has that pid."""
    stale = synth_copy.parent / f".tmp-old-{synth_copy.name}-{os.getpid()}"
    stale.mkdir()
    (stale / "design.json").write_text("{}")
    assert synth_show.run_cli("hinf", synth_copy, figures=False) == 0, capsys.readouterr().err
    assert marker(synth_copy)["kind"] == "synth"
    assert (stale / "design.json").read_text() == "{}"  # young: perhaps a live old-version run


def test_stale_temporary_folders_are_cleaned_only_when_ours(synth_copy, capsys):
    parent, name = synth_copy.parent, synth_copy.name
    ours = parent / f".tmp-new-{name}-abcdefgh"  # a killed run's, marked
    ours.mkdir()
    (ours / MARKER).write_text(json.dumps({"tool": "hsttune", "kind": "synth", "temp": {
        "target": name, "role": "new", "pid": 1}}))
    # unmarked names of ours, two hours old: a user's folder may be named so (a user's
    # .tmp-results-backup01 was deleted): one holding files is left, an empty one removed
    old = parent / f".tmp-{name}-qwertyui"
    empty = parent / f".tmp-new-{name}-asdfghjk"
    old_pid = parent / f".tmp-old-{name}-2024"  # the older naming's old folder, unmarked
    young = parent / f".tmp-{name}-zxcvbnmp"  # the old naming, young: left alone
    theirs = parent / ".tmp-new-other-abcdefgh"  # another folder's
    mine = parent / ".tmp-notes"  # not hsttune's at all
    for d in (old, old_pid, young, theirs, mine):
        d.mkdir()
        (d / "x.png").write_bytes(b"x")
    empty.mkdir()
    for d in (old, empty, old_pid):
        os.utime(d, (time.time() - 7200,) * 2)
    assert synth_show.run_cli("hinf", synth_copy, gamma=3.5, figures=False) == 1
    assert "left as it was" in capsys.readouterr().err
    assert not ours.exists() and not empty.exists()
    for d in (old, old_pid, young, theirs, mine):
        assert (d / "x.png").read_bytes() == b"x", d


KILLED = """
import os, signal, sys
from pathlib import Path
from hsttune.show import synth
mode, out = sys.argv[1], Path(sys.argv[2])
if mode == "writing":
    synth.report_text = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
else:
    real = os.replace
    def replace(a, b):
        real(a, b)
        if Path(a).resolve() == out.resolve():  # the old folder moved aside, the new not in
            os.kill(os.getpid(), signal.SIGKILL)
    os.replace = replace
synth.run_cli("hinf", out, figures=False)
"""


def test_sigkill_leftovers_are_cleaned_and_a_half_swap_is_put_back(synth_copy, capsys):
    before = snapshot(synth_copy)
    for mode in ("writing", "swapping"):
        p = subprocess.run([sys.executable, "-c", KILLED, mode, str(synth_copy)], env=env(),
                           capture_output=True, text=True, timeout=120, check=False)
        assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    assert not synth_copy.exists() and len(leftovers(synth_copy.parent)) == 2
    assert synth_show.run_cli("hinf", synth_copy, gamma=3.5, figures=False) == 1
    capsys.readouterr()
    assert snapshot(synth_copy) == before  # the old folder, back in place
    assert leftovers(synth_copy.parent) == []


# ---- tune and pareto at once; links --------------------------------------------------

@pytest.mark.parametrize("holder,cmd", [("pareto", "tune"), ("tune", "pareto")])
def test_a_second_writer_of_a_folder_is_refused(tmp_path, capsys, holder, cmd, no_solve):
    """tune replaces OUT and carries OUT/pareto over; pareto replaces OUT/pareto: one lock."""
    out = tmp_path / "classical"
    shutil.copytree(RESULTS / "classical", out)
    before = snapshot(out)
    spec = (quick_spec(tmp_path / "q.toml") if cmd == "tune"
            else ROOT / "specs" / "classical.toml")
    with preflight(out, holder):
        assert main([cmd, str(spec), "--out", str(out), "--quiet"]) == 2
    shown = out if cmd == "tune" else out / "pareto"
    assert "another hsttune run is writing" in refused(capsys, shown)
    assert snapshot(out) == before


def test_tune_carries_the_pareto_front_over_and_marks_its_folder(tmp_path, capsys):
    """A committed folder (no marker yet) is accepted; the tune writes its marker."""
    out = tmp_path / "classical"
    shutil.copytree(RESULTS / "classical", out)
    front = snapshot(out / "pareto")
    spec = quick_spec(tmp_path / "q.toml")
    assert main(["tune", str(spec), "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert snapshot(out / "pareto") == front
    m = marker(out)
    assert m["kind"] == "tune" and m["spec"] == {"name": "quick", "path": str(spec)}
    assert m["version"] and {"design.json", "timings.json", "report.md"} <= set(m["files"])
    assert not any(f.startswith("pareto") for f in m["files"])
    assert leftovers(tmp_path) == [] and leftovers(out) == []
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".lock")] == []


def test_a_symlinked_out_stays_a_link_to_fresh_results(synth_copy, capsys):
    link = synth_copy.parent / "latest"
    link.symlink_to(synth_copy.name)
    (synth_copy / "design.json").write_text('{"old": true, "synthesis": {}}')
    assert synth_show.run_cli("hinf", link, figures=False) == 0, capsys.readouterr().err
    assert link.is_symlink() and os.readlink(link) == synth_copy.name
    assert "gamma" in json.loads((synth_copy / "design.json").read_text())
    assert leftovers(synth_copy.parent) == []


# ---- unusable --out: one line, exit 2, before the solve ------------------------------

def _under_a_file(tmp_path):
    (tmp_path / "f").write_text("a file")
    return tmp_path / "f" / "out"


def _dangling_link(tmp_path):
    (tmp_path / "gone").symlink_to(tmp_path / "nowhere")
    return tmp_path / "gone"


def _full_disk(tmp_path, monkeypatch=None):
    class Full:
        f_bavail, f_frsize = 3, 4096
    monkeypatch.setattr(os, "statvfs", lambda p: Full())
    return tmp_path / "out"


@pytest.mark.parametrize("make", [_under_a_file, _dangling_link, _full_disk],
                         ids=["under-a-file", "dangling-link", "full-disk"])
def test_unusable_out_is_refused_before_the_solve(tmp_path, capsys, monkeypatch, make,
                                                  no_solve):
    out = make(tmp_path, monkeypatch) if make is _full_disk else make(tmp_path)
    spec = quick_spec(tmp_path / "q.toml")
    assert main(["tune", str(spec), "--out", str(out), "--quiet"]) == 2
    refused(capsys, out)


def test_read_only_parent_is_refused_before_the_solve(tmp_path, capsys, monkeypatch, no_solve):
    """chmod 555 for a user; root writes anyway, so for root the kernel's answer is faked."""
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o555)
    ro.chmod(0o555)
    if os.geteuid() == 0:
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, m, **k: Path(p) != ro and real(p, m, **k))
    spec = quick_spec(tmp_path / "q.toml")
    try:
        assert main(["tune", str(spec), "--out", str(ro / "out"), "--quiet"]) == 2
    finally:
        ro.chmod(0o755)
    assert "cannot write in " in refused(capsys, ro / "out")
    assert os.listdir(ro) == []


def test_disk_full_while_writing_is_one_line_and_keeps_the_folder(synth_copy, capsys,
                                                                  monkeypatch):
    def full(path, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(synth_show, "write_json", full)
    before = snapshot(synth_copy)
    assert main(["synth", "hinf", "--out", str(synth_copy)]) == 2
    line = refused(capsys, synth_copy)
    assert "No space left on device" in line and "left as it was" in line
    assert snapshot(synth_copy) == before and leftovers(synth_copy.parent) == []


# ---- synth --gamma --------------------------------------------------------------------

@pytest.mark.parametrize("gamma", ["nan", "-1", "0", "inf", "1e308"])
def test_synth_refuses_a_gamma_that_is_not_positive_and_finite(tmp_path, capsys, gamma,
                                                               no_solve):
    assert main(["synth", "hinf", "--gamma", gamma, "--out", str(tmp_path / "x")]) == 2
    line = one_line(capsys.readouterr().err)
    assert "--gamma: " in line and "(expected a positive number below 1e+06)" in line
    assert not (tmp_path / "x").exists()


# ---- a closed or full stdout never turns a success into a failure ---------------------

class Broken:
    """A stdout whose reader went away; counts the attempts."""

    writes = 0

    def write(self, s):
        Broken.writes += 1
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(errno.EPIPE, "Broken pipe")

    def fileno(self):
        raise OSError("no file descriptor")


SYNTH = "import sys; from hsttune.show.synth import run_cli; sys.exit(run_cli('hinf', sys.argv[1]))"


@pytest.mark.parametrize("stdout", ["full", "closed"])
def test_synth_success_survives_a_full_or_closed_stdout(tmp_path, stdout):
    out = tmp_path / "syn"
    if stdout == "full":
        with open("/dev/full", "w") as full:
            p = subprocess.run([sys.executable, "-c", SYNTH, str(out)], env=env(), stdout=full,
                               stderr=subprocess.PIPE, text=True, timeout=120, check=False)
        code, err = p.returncode, p.stderr
    else:
        p = subprocess.Popen([sys.executable, "-c", SYNTH, str(out)], env=env(),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        p.stdout.close()  # the reader is gone before the first line
        err = p.stderr.read()
        code = p.wait(timeout=120)
    assert code == 0 and err == "", err[-2000:]
    assert marker(out)["kind"] == "synth" and (out / "design.json").exists()


def test_analyze_success_survives_a_closed_stdout(tmp_path, monkeypatch, capsys):
    out = tmp_path / "published"
    monkeypatch.setattr(sys, "stdout", Broken())
    assert main(["analyze", "--out", str(out)]) == 0
    assert marker(out)["kind"] == "analyze" and (out / "metrics.json").exists()
    assert {"metrics.json", "report.md"} <= set(marker(out)["files"])


def test_pareto_success_survives_a_closed_stdout_and_writes_first(tmp_path, monkeypatch):
    from hsttune.show import pareto

    class Front:
        def __init__(self, sw):
            self.sweep = sw

        def validated(self):
            return [1]

    def write(spec, fronts, out, timing):
        assert Broken.writes == 0, "printed before the front was written"
        with results_dir(out, "pareto", spec.name, spec.path) as tmp:
            (tmp / "README.md").write_text("# Pareto fronts of `classical`\n")

    monkeypatch.setattr(pareto, "solve_sweeps",
                        lambda spec, sweeps, *a, **k: ([[] for _ in sweeps], 0))
    monkeypatch.setattr(pareto, "make_front", lambda sw, solves: Front(sw))
    monkeypatch.setattr(pareto, "_counts", lambda fr: "1 solved")
    monkeypatch.setattr(pareto, "write_pareto", write)
    monkeypatch.setattr(sys, "stdout", Broken())
    Broken.writes = 0
    out = tmp_path / "classical"
    assert main(["pareto", str(ROOT / "specs" / "classical.toml"), "--out", str(out),
                 "--quiet"]) == 0
    assert Broken.writes > 0  # it did try to print, after writing
    assert marker(out / "pareto")["kind"] == "pareto"
    assert marker(out / "pareto")["files"] == ["README.md"]


# ---- property: no corruption of a results folder ever costs a user file ---------------

TOOL = {  # what a writer of each kind puts in its folder (a few names of each pattern)
    "tune": {"design.json": b'{"spec": {}}', "report.md": b"# t", "bode_loop.png": b"p"},
    "synth": {"design.json": b'{"synthesis": {}}', "report.md": b"# s", "nichols.png": b"p"},
    "analyze": {"metrics.json": b"{}", "report.md": b"# a", "nichols.png": b"p"},
    "pareto": {"README.md": b"# Pareto fronts of `x`", "r.json": b"{}", "r.csv": b"a",
               "knee-r/design.json": b"{}", "knee-r/bode_loop.png": b"p"},
}
USER_NAMES = ["notes.txt", ".hidden", "spec.toml", "data.bin"]
PLACES = ["top", "figs", "pareto", "knee-r", "sibling"]

corruption = st.one_of(
    st.tuples(st.just("user"), st.sampled_from(PLACES), st.sampled_from(USER_NAMES),
              st.binary(max_size=16)),
    st.tuples(st.just("file-for-folder"), st.sampled_from(["target", "pareto", "knee-r"]),
              st.binary(max_size=16)),
    st.tuples(st.just("stale"), st.sampled_from(["marked-new", "marked-old", "legacy-new",
                                                 "legacy-old"]), st.booleans()),
    st.tuples(st.just("marker"), st.sampled_from([b"not json", b'{"tool": "other"}', b"[]",
                                                  b'{"tool": "hsttune", "kind": "OTHER", '
                                                  b'"files": []}'])),
)


def _write(path: Path, data: bytes, user: dict) -> None:
    if any(p.exists() and not p.is_dir() for p in path.parents) or path.is_dir():
        return  # a file already stands where a folder would be needed
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    user[path] = data


def _corrupt(base: Path, kind: str, target: Path, c: tuple, user: dict) -> None:
    tool_paths = {target / n for n in TOOL[kind]}
    if c[0] == "user":
        _, place, name, data = c
        where = {"top": target, "figs": target / "figs", "pareto": base / "out" / "pareto",
                 "knee-r": target / "knee-r", "sibling": base}[place]
        if where / name not in tool_paths and where / name not in user:
            _write(where / name, data, user)
    elif c[0] == "file-for-folder":
        p = {"target": target, "pareto": base / "out" / "pareto", "knee-r": target / "knee-r"}[c[1]]
        if p.is_dir() and not any(p in q.parents for q in user):
            shutil.rmtree(p)  # only tool files in it
        if not p.exists():
            _write(p, c[2], user)
    elif c[0] == "stale" and target.parent.is_dir():
        role, aged = c[1], c[2]
        name = (f".tmp-{role.split('-')[1]}-{target.name}-abcdefgh" if role.startswith("marked")
                else f".tmp-{target.name}-qwertyui" if role == "legacy-new"
                else f".tmp-old-{target.name}-4242")
        d = target.parent / name
        (d / target.name if role == "marked-old" else d).mkdir(parents=True, exist_ok=True)
        if role.startswith("marked"):
            (d / MARKER).write_text(json.dumps({"tool": "hsttune", "kind": kind, "temp": {
                "target": target.name, "role": role.split("-")[1]}}))
        (d / "design.json").write_bytes(b"{}")  # a killed run's own files: no user's
        if aged:
            os.utime(d, (time.time() - 7200,) * 2)
    elif c[0] == "marker":  # another tool's, or another kind's
        other = next(k for k in sorted(TOOL) if k != kind)
        if not target.exists() or target.is_dir():
            _write(target / MARKER, c[1].replace(b"OTHER", other.encode()), user)


def _fill(target: Path, kind: str, how: str) -> None:
    if how == "marked":
        with results_dir(target if kind != "pareto" else target.parent, kind) as tmp:
            for n, b in TOOL[kind].items():
                (tmp / n).parent.mkdir(exist_ok=True)
                (tmp / n).write_bytes(b)
    elif how in ("legacy", "empty"):
        target.mkdir(parents=True)
        for n, b in TOOL[kind].items() if how == "legacy" else ():
            (target / n).parent.mkdir(exist_ok=True)
            (target / n).write_bytes(b)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(sorted(TOOL)), how=st.sampled_from(["new", "empty", "legacy",
                                                               "marked"]),
       corruptions=st.lists(corruption, max_size=4))
def test_no_corruption_of_a_results_folder_costs_a_user_file(kind, how, corruptions):
    with tempfile.TemporaryDirectory() as d:
        base = Path(d)
        out = base / "out"
        target = out / "pareto" if kind == "pareto" else out
        _fill(target, kind, how)
        user: dict[Path, bytes] = {}
        for c in corruptions:
            _corrupt(base, kind, target, c, user)
        try:
            with results_dir(out, kind, "s", "s.toml") as tmp:
                for n, b in TOOL[kind].items():
                    (tmp / n).parent.mkdir(exist_ok=True)
                    (tmp / n).write_bytes(b + b" new")
            ok = True
        except OutError as e:
            assert "\n" not in str(e) and ": --out: " in str(e)
            ok = False
        for p, data in user.items():
            assert p.is_file() and p.read_bytes() == data, (p, corruptions)
        event("written" if ok else "refused")
        if ok:
            assert read_kind(target) == kind
        assert not [p for p in base.rglob("*.lock")]


def read_kind(folder: Path) -> str:
    return outputs.read_marker(folder)["kind"]


# ---- a user's folder that looks like ours; a folder inside another; a parked swap ----

@pytest.mark.parametrize("kind,key_file", [("tune", "design.json"), ("analyze", "metrics.json")])
def test_a_users_folder_with_a_json_of_our_name_is_refused(tmp_path, capsys, no_solve, kind,
                                                           key_file):
    """A marker-less folder was taken for one of ours from any JSON object named
    design.json or metrics.json, and replaced whole: the user's photo.png deleted, their
    report.md and coefficients.csv overwritten.  Now its key file must carry what hsttune
    writes (folders.DESIGN_KEYS / METRICS_KEYS) and its figures their own names."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / key_file).write_text('{"accuracy": 0.93}')
    (out / "report.md").write_text("# my thesis\n")
    (out / "photo.png").write_bytes(b"\x89PNG mine")
    (out / "coefficients.csv").write_text("a,b\n")
    before = snapshot(out)
    args = ["tune", str(quick_spec(tmp_path / "q.toml"))] if kind == "tune" else ["analyze"]
    assert main([*args, "--out", str(out), "--quiet"][: None if kind == "tune" else 3]) == 2
    assert "is not " in refused(capsys, out)
    assert snapshot(out) == before
    # the same folder with a design.json of ours and a photo: the photo is not a figure
    if kind == "tune":
        shutil.copy(RESULTS / "classical" / "design.json", out / "design.json")
        (out / "coefficients.csv").unlink()
        before = snapshot(out)
        assert main([*args, "--out", str(out), "--quiet"]) == 2
        assert "photo.png" in refused(capsys, out) and snapshot(out) == before


@pytest.mark.parametrize("cmd", ["tune", "pareto"])
def test_a_folder_inside_another_results_folder_is_refused(tmp_path, capsys, no_solve, cmd):
    """`tune --out R/pareto/knee-rolloff` replaced a knee of R's fronts with a tune folder
    (and `pareto` wrote a pareto/ into it): a marked folder among the parents refuses."""
    r = tmp_path / "R"
    shutil.copytree(RESULTS / "classical", r)
    spec = (quick_spec(tmp_path / "q.toml") if cmd == "tune"
            else ROOT / "specs" / "classical.toml")
    (r / MARKER).write_text(json.dumps({"tool": "hsttune", "kind": "tune", "files": sorted(
        p.name for p in r.iterdir() if p.is_file())}))
    before = snapshot(r)
    knee = r / "pareto" / "knee-rolloff"
    assert main([cmd, str(spec), "--out", str(knee), "--quiet"]) == 2
    line = refused(capsys, knee)  # pareto: its --out, the host of pareto/
    assert f"is inside {r / 'pareto'}, a results folder of hsttune pareto" in line
    assert snapshot(r) == before


def test_pareto_puts_a_parked_tune_folder_back_before_writing_into_it(tmp_path):
    """A run killed mid-swap leaves the old tune folder parked in .tmp-old-s-XXXXXXXX/s and
    s gone.  pareto, run first, made a new s/ holding only pareto/, and the next tune then
    deleted the parked folder: the old results lost.  pareto's preflight puts it back."""
    s = tmp_path / "s"
    shutil.copytree(RESULTS / "classical", s)
    (s / MARKER).write_text(json.dumps({"tool": "hsttune", "kind": "tune", "files": sorted(
        p.name for p in s.iterdir() if p.is_file())}))
    before = snapshot(s)
    hold = outputs._mkdtemp(s, "old", None)
    os.replace(s, hold / "s")  # where _swap parks it, killed before the new one went in
    with preflight(s, "pareto"):
        assert snapshot(s) == before
    assert leftovers(tmp_path) == []


def _closed_std():
    os.close(1)
    os.close(2)


def test_a_tune_started_with_stdout_and_stderr_closed_writes_its_results(tmp_path):
    """`hsttune tune ... >&- 2>&-`: Python leaves sys.stdout and sys.stderr None, and the
    first file the run opened took fd 2.  The tune exited 1 with a traceback (stdout
    closed) or wrote nothing and exited 1 (stderr closed); now the null device stands in
    and the tune succeeds (cli._standard_fds)."""
    spec = quick_spec(tmp_path / "q.toml")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "hsttune", "tune", str(spec), "--out", str(out)],
                       cwd=tmp_path, env=env(), stdin=subprocess.DEVNULL,
                       preexec_fn=_closed_std, timeout=240, check=False)
    assert p.returncode == 0
    assert marker(out)["kind"] == "tune" and (out / "design.json").is_file()
    assert leftovers(tmp_path) == []


def test_a_name_too_long_for_the_temporary_folder_is_refused_before_the_solve(
        tmp_path, capsys, no_solve):
    """A 245-byte --out name: the temporary folder beside it (.tmp-new-NAME-XXXXXXXX) would
    exceed the 255-byte limit, found only after the solve ("cannot write the results")."""
    out = tmp_path / ("r" * 245)
    assert main(["tune", str(quick_spec(tmp_path / "q.toml")), "--out", str(out),
                 "--quiet"]) == 2
    assert "is too long for the temporary folder" in refused(capsys, out)
    assert not out.exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("cmd", ["tune", "pareto", "analyze", "synth"])
def test_an_empty_out_is_refused(tmp_path, capsys, no_solve, cmd, monkeypatch):
    """`--out ""` was taken as no --out: tune and pareto wrote their default
    results/<spec name> folder."""
    monkeypatch.chdir(tmp_path)
    arg = {"tune": [str(ROOT / "specs" / "classical.toml")], "pareto": [
        str(ROOT / "specs" / "classical.toml")], "analyze": [], "synth": ["hinf"]}[cmd]
    assert main([cmd, *arg, "--out", ""]) == 2
    line = one_line(capsys.readouterr().err)
    assert line == f"hsttune {cmd}: --out: is empty (expected a folder path)"
    assert list(tmp_path.iterdir()) == []


def test_a_temporary_folder_with_read_only_folders_inside_is_removed(tmp_path, monkeypatch):
    """A copy of a read-only pareto/ carried into the temporary folder could not be
    emptied as a non-root user, and such folders piled up beside the results.  The
    removal makes what is inside writable and goes on; nothing outside it is touched (as
    root no permission stops it, so here an unlink that fails until its folder is made
    writable stands in for one)."""
    tmp = tmp_path / ".tmp-new-x-abcdefgh"
    (tmp / "pareto" / "knee-a").mkdir(parents=True)
    (tmp / "pareto" / "knee-a" / "design.json").write_text("{}")
    os.chmod(tmp / "pareto" / "knee-a", 0o555)
    os.chmod(tmp / "pareto", 0o555)
    parent_mode = tmp_path.stat().st_mode
    real_unlink = os.unlink

    def unlink(path, *a, **k):  # what a non-root user meets in a read-only folder
        fd = k.get("dir_fd")
        folder = os.path.dirname(path) if fd is None else f"/proc/self/fd/{fd}"
        if not os.stat(folder).st_mode & 0o200:
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_unlink(path, *a, **k)

    monkeypatch.setattr(os, "unlink", unlink)
    outputs._remove(tmp)
    assert not tmp.exists() and tmp_path.stat().st_mode == parent_mode


def test_a_copy_of_a_results_folder_with_a_name_like_ours_is_left(synth_copy, capsys):
    """A user's copies of a results folder (its marker inside) named like our temporary
    folders: .tmp-new-<name>-backup01 was deleted at any age, and .tmp-old-<name>-2024,
    two hours old, was moved in place of the missing target and then replaced.  Ours
    carry their own .hsttune-temp.json until the commit; these are left."""
    parent, name = synth_copy.parent, synth_copy.name
    fresh = parent / f".tmp-new-{name}-backup01"
    old = parent / f".tmp-old-{name}-2024"
    for d in (fresh, old):
        shutil.copytree(synth_copy, d)
        (d / "mine.txt").write_text("mine")
    os.utime(old, (time.time() - 7200,) * 2)
    kept = {d: snapshot(d) for d in (fresh, old)}
    shutil.rmtree(synth_copy)  # the target gone: the old one was moved in its place
    assert synth_show.run_cli("hinf", synth_copy, figures=False) == 0, capsys.readouterr().err
    assert {d: snapshot(d) for d in (fresh, old)} == kept
    assert marker(synth_copy)["kind"] == "synth" and not (synth_copy / "mine.txt").exists()
    assert not (synth_copy / outputs.TEMP_MARKER).exists()  # removed at the commit
    assert outputs.TEMP_MARKER not in marker(synth_copy)["files"]


def test_the_figure_names_a_legacy_folder_may_hold_are_those_the_commands_write():
    """folders.FIGURES (the pictures a marker-less tune, synth or analyze folder may hold)
    against the figures of every committed results folder of those kinds: a figure added
    to the reports and missing there would make an old folder of ours look foreign."""
    from hsttune.show.folders import FIGURES

    seen = set()
    for d in RESULTS.iterdir():
        m = outputs.read_marker(d) if d.is_dir() else None
        if m and m.get("kind") in ("tune", "synth", "analyze"):
            seen |= {p.name for p in d.glob("*.png")}
    assert seen == set(FIGURES)
