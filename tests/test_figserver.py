"""The figure helper (hsttune.show.figserver): the same files as drawn in process, the
same published part of the report, and nothing written once it is stopped."""

import os
import signal
import time

import pytest

from hsttune.model.designs import published
from hsttune.model.loop import Loop
from hsttune.show import figserver
from hsttune.show.report import figure_data, figure_jobs

LOOPS = ("original", "classical")


def _jobs(out, scenario=None):
    loops = {n: Loop.of(published(n), "paper", None, scenario) for n in LOOPS}
    return figure_jobs(figure_data(loops, scenario), out, (20.0, 5.0), scenario)


def _bytes(folder, names):
    return {f: (folder / f).read_bytes() for f in names}


@pytest.fixture
def helper(monkeypatch):
    monkeypatch.setenv("HSTTUNE_WORKERS", "2")
    yield figserver
    figserver.stop()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_the_helper_draws_the_bytes_drawn_in_process(tmp_path, monkeypatch, helper):
    """Four figures drawn on the helper and its fork are byte for byte those drawn here
    (one process, no workers), and the helper stays up for the next list."""
    (tmp_path / "here").mkdir()
    (tmp_path / "helper").mkdir()
    names, jobs = _jobs(tmp_path / "helper")
    assert helper.start()
    pid = helper.helper_pid()
    with helper.drawing(jobs):
        pass
    assert helper.helper_pid() == pid and not _gone(pid)
    helper.stop()
    assert _gone(pid)
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    names_here, jobs_here = _jobs(tmp_path / "here")
    helper.draw_figures(jobs_here)
    got, want = _bytes(tmp_path / "helper", names), _bytes(tmp_path / "here", names_here)
    assert len(want) == 4 and all(len(b) > 10_000 for b in want.values())
    assert got == want


def test_an_error_in_the_block_kills_the_helper_before_it_leaves(tmp_path, helper):
    """An exception (an interrupt) while the helper draws: the helper and its fork are
    gone when it propagates, and nothing is written afterwards."""
    _, jobs = _jobs(tmp_path)
    assert helper.start()
    pid = helper.helper_pid()
    with pytest.raises(KeyboardInterrupt), helper.drawing(jobs):
        raise KeyboardInterrupt
    assert helper.helper_pid() is None and _gone(pid)
    before = sorted(p.name for p in tmp_path.iterdir())
    time.sleep(1.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_helper_that_died_leaves_the_figures_to_this_process(tmp_path, helper):
    """A killed helper: every figure is still drawn (without it), the same bytes."""
    names, jobs = _jobs(tmp_path / "a")
    (tmp_path / "a").mkdir()
    assert helper.start()
    os.kill(helper.helper_pid(), signal.SIGKILL)
    helper.draw_figures(jobs)
    assert helper.helper_pid() is None
    names_b, jobs_b = _jobs(tmp_path / "b")
    (tmp_path / "b").mkdir()
    helper.draw_figures(jobs_b)
    assert _bytes(tmp_path / "a", names) == _bytes(tmp_path / "b", names_b)


def test_a_figure_the_helper_cannot_draw_raises_here(tmp_path, helper):
    """A job that fails on the helper is drawn again here, and its error raised here."""
    _, jobs = _jobs(tmp_path / "missing")  # the folder does not exist
    assert helper.start()
    with pytest.raises(FileNotFoundError):
        helper.draw_figures(jobs)


def test_no_helper_with_one_worker(monkeypatch):
    monkeypatch.setenv("HSTTUNE_WORKERS", "1")
    assert not figserver.start() and figserver.helper_pid() is None
