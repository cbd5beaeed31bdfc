"""Results folders: one contract for every command (tune, pareto, synth, analyze).

hsttune writes only inside a folder it owns, marked by ``.hsttune.json``: the
command (its *kind*), the spec, the version and the files it wrote (manifest).
Any other existing non-empty ``--out`` is refused (:class:`OutError`, exit 2),
as are a folder of another kind and one holding files not in its manifest (a
folder from before the marker: names its kind does not write).
:func:`preflight` checks this, the parent and the free space before any
solving and takes a lock beside the folder; :func:`results_dir` builds the new
folder in a temporary sibling and swaps it in: the commit point, recorded in
:data:`COMMITTED`, with SIGINT/SIGTERM held back until the old folder is gone.
Temporary folders of killed runs are cleaned (or put back) under the lock.  Which
folders are ours, of which kind: :mod:`hsttune.show.folders`.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from hsttune.show.folders import KINDS, MARKER, OutError, check_folder, load_json, read_marker

TEMP_MARKER = ".hsttune-temp.json"  # in our temporary folders only (_mkdtemp)
STALE_S = 3600.0  # a folder of our temporary names without a marker, this old and empty, goes
MIN_FREE = 16 << 20  # bytes free on the target's device, checked before solving
COMMITTED: list[str] = []  # results folders swapped in by this process, in order


def say(text: str, err: bool = False) -> None:
    """Print, but never let a closed or full stdout/stderr turn a success into a failure."""
    stream = sys.stderr if err else sys.stdout
    try:
        print(text, file=stream, flush=True)
    except (OSError, ValueError):
        try:  # what is still buffered would fail again at exit: send it nowhere
            fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(fd, stream.fileno())
            os.close(fd)
        except (OSError, ValueError, AttributeError):
            pass


def _remove(folder: Path) -> None:
    """Remove a temporary folder of ours, read-only entries too: a copy of a read-only
    pareto/ carried into it could not be emptied (its folders not writable), and the
    temporary folders piled up beside the results (seen as a non-root user)."""
    top = os.path.realpath(folder)

    def writable(fn, path, _exc):
        parent = os.path.realpath(os.path.dirname(path))
        if not os.path.lexists(path) or os.path.commonpath([top, parent]) != top:
            return  # gone already, or not inside the folder: nothing of anyone else's
        try:
            os.chmod(parent, 0o700)
            if os.path.isdir(path) and not os.path.islink(path):
                os.chmod(path, 0o700)
            fn(path)
        except OSError:
            pass

    if sys.version_info >= (3, 12):
        shutil.rmtree(folder, onexc=writable)
    else:
        shutil.rmtree(folder, onerror=writable)


def write_json(path: Path, data: object) -> None:
    Path(path).write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")


def _mkdtemp(target: Path, role: str, kind: str | None) -> Path:
    """``.tmp-<role>-<name>-XXXXXXXX`` beside ``target``, marked as ours."""
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{role}-{target.name}-", dir=target.parent))
    tmp.chmod(0o755)  # mkdtemp makes it owner-only; results are for everyone to read
    temp = {"target": target.name, "role": role, "pid": os.getpid(), "time": time.time()}
    try:
        write_json(tmp / MARKER, {"tool": "hsttune", "kind": kind, "temp": temp})
        # the same, kept when the results' marker replaces MARKER, until the commit
        # (_swap): what tells a killed run's folder from a user's copy of a results
        # folder of a name like ours (such a copy was deleted, at any age)
        write_json(tmp / TEMP_MARKER, {"tool": "hsttune", "temp": temp})
    except BaseException:
        _remove(tmp)
        raise
    return tmp


def _clean_stale(target: Path) -> None:
    """Remove (or put back) temporary folders of ``target`` of killed runs (lock held)."""
    name, parent, n = target.name, target.parent, re.escape(target.name)
    ours = re.compile(rf"\.tmp-(new|old)-{n}-[a-z0-9_]{{8}}")
    # unmarked names of ours: the older naming (.tmp-<name>-X, .tmp-old-<name>-<pid>), or
    # ours killed before their marker was written; removed only when empty
    legacy = re.compile(rf"\.tmp-(?:(?:new|old)-)?{n}-[a-z0-9_]{{8}}|\.tmp-old-{n}-\d+")
    try:
        entries = [e for e in os.scandir(parent) if e.name.startswith(".tmp-")
                   and e.is_dir(follow_symlinks=False)]
    except OSError:
        return
    for e in entries:
        p, m, mine = Path(e.path), read_marker(e.path), ours.fullmatch(e.name)
        t = (m or {}).get("temp") or (load_json(p / TEMP_MARKER) or {}).get("temp")
        try:
            if mine and isinstance(t, dict) and t.get("target") == name:
                old = p / name if mine.group(1) == "old" else None  # marked: ours
            elif (legacy.fullmatch(e.name) and m is None
                  and time.time() - e.stat(follow_symlinks=False).st_mtime > STALE_S):
                # a name of ours without a temporary marker, so perhaps not ours at all (a
                # user's .tmp-results-backup01 was deleted, a user's .tmp-old-results-2024
                # moved into place): an empty one is removed, anything else is left
                with contextlib.suppress(OSError):
                    p.rmdir()  # only if empty
                continue
            else:
                continue
            if old is not None and old.is_dir() and not os.path.lexists(target):
                os.replace(old, target)  # killed mid-swap: the old folder is the one to keep
        except OSError:
            continue
        _remove(p)


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM wait until the block is done, then take effect (main thread)."""
    got: list[int] = []
    main = threading.current_thread() is threading.main_thread()
    old = {n: signal.signal(n, lambda n, _: got.append(n))
           for n in (signal.SIGINT, signal.SIGTERM)} if main else {}
    try:
        yield
    finally:
        for n, h in old.items():
            signal.signal(n, h if h is not None else signal.SIG_DFL)
        for n in dict.fromkeys(got):
            signal.raise_signal(n)


def _swap(tmp: Path, target: Path, label: str) -> None:
    """Put ``tmp`` in place of ``target``: the commit point, not interruptible."""
    with _signals_held():
        hold = None
        if os.path.lexists(target):
            hold = _mkdtemp(target, "old", None)
            try:
                os.replace(target, hold / target.name)
            except BaseException:
                _remove(hold)
                raise
        try:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp / TEMP_MARKER)  # not part of the results
            os.replace(tmp, target)
        except BaseException:
            if hold is not None:
                os.replace(hold / target.name, target)  # put the old folder back
                _remove(hold)
            raise
        COMMITTED.append(label)
        if hold is not None:
            _remove(hold)


def _carry(src: Path, dst: Path) -> None:
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        shutil.copytree(src, dst, symlinks=True)


@contextmanager
def atomic_dir(target: Path, keep: tuple[str, ...] = ()) -> Iterator[Path]:
    """The bare swap (no checks, lock or marker; commands use :func:`results_dir`): yield a
    temporary folder that replaces ``target`` on success, ``keep`` entries carried over."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = _mkdtemp(target, "new", None)
    try:
        yield tmp
        (tmp / MARKER).unlink()
        for name in keep:
            if not os.path.lexists(tmp / name) and os.path.lexists(target / name):
                _carry(target / name, tmp / name)
        _swap(tmp, target, str(target))
    finally:
        _remove(tmp)



def _real(path: Path, shown: str) -> Path:
    """``path`` with every link resolved; a link to nothing is refused."""
    if path.is_symlink() and not path.exists():
        raise OutError(f"{shown}: --out: is a symbolic link to {os.readlink(path)}, which does "
                       "not exist (expected a folder, a new path or a link to a folder)")
    real = Path(os.path.realpath(path))
    if real.name in ("", ".", ".."):
        raise OutError(f"{shown}: --out: is {real} (expected a folder below it)")
    return real


def _make_parents(folder: Path, shown: str, made: list[Path]) -> None:
    """``folder`` as a writable directory, creating what is missing (recorded in ``made``)."""
    todo, p = [], folder
    while not os.path.lexists(p):
        todo.append(p)
        p = p.parent
    if not p.is_dir():
        raise OutError(f"{shown}: --out: {p} is not a folder (expected a path inside folders)")
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutError(f"{shown}: --out: cannot write in {p}: permission denied (expected a "
                       "writable folder)")
    for d in reversed(todo):
        try:
            d.mkdir()
        except OSError as e:
            raise OutError(f"{shown}: --out: cannot create {d}: {e.strerror} (expected a "
                           "writable folder)") from None
        made.append(d)


def replaceable(shown: str, target: Path) -> None:
    """Refuse, before the solve, a target that the swap could not replace: found only
    after it, the results were lost ("cannot write the results")."""
    if len(f".tmp-new-{target.name}-12345678".encode()) > 255:
        raise OutError(f"{shown}: --out: the name {target.name[:20]}... is too long for the "
                       "temporary folder beside it (expected a name of at most 238 bytes)")
    if target.is_dir() and os.path.ismount(target):
        raise OutError(f"{shown}: --out: is a mount point, which cannot be replaced (expected "
                       "a folder inside it)")
    if target.is_dir() and not os.access(target, os.W_OK):
        raise OutError(f"{shown}: --out: is read-only: moving it aside needs write access to "
                       "it (expected a writable folder)")


class Session:
    """A results folder reserved by :func:`preflight`: checked, locked, until closed."""

    def __init__(self, out: Path, kind: str, spec_name: str | None, spec_path: str | None):
        self.kind, self.shown, self.made, self.fd = kind, str(out), [], None
        self.spec = {"name": spec_name, "path": None if spec_path is None else str(spec_path)}
        k = KINDS[kind]
        if k.sub:
            self.host = _real(Path(out), self.shown)
            self.shown = str(Path(out) / k.sub)
            self.target = _real(self.host / k.sub, self.shown)
        else:
            self.host = None
            self.target = _real(Path(out), self.shown)
        base = self.host or self.target
        self.lock = base.parent / f".{base.name}.lock"

    def open(self) -> "Session":
        _make_parents(self.lock.parent, self.shown, self.made)
        st = os.statvfs(self.lock.parent)
        if (free := st.f_bavail * st.f_frsize) < MIN_FREE:
            raise OutError(f"{self.shown}: --out: only {free >> 20} MiB free on the device of "
                           f"{self.lock.parent} (expected at least {MIN_FREE >> 20} MiB)")
        self._lock()
        try:
            if self.host is not None:  # pareto/'s host first: a killed swap of the tune
                _clean_stale(self.host)  # folder is put back before pareto/ goes in it
            _clean_stale(self.target)  # first: a killed run's temporary folders are ours
            if self.target.is_dir():
                for o in KINDS[self.kind].others:
                    _clean_stale(self.target / o)
            if self.host is not None:
                check_folder(str(Path(self.shown).parent), self.host, KINDS[self.kind].host)
                _make_parents(self.target.parent, self.shown, self.made)
            self.check()
        except BaseException:
            self.close()
            raise
        _OPEN.append(self)
        return self

    def _lock(self) -> None:
        while True:
            try:
                fd = os.open(self.lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW,
                             0o644)
            except OSError as e:
                raise OutError(f"{self.shown}: --out: cannot write in {self.lock.parent}: "
                               f"{e.strerror} (expected a writable folder)") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                os.close(fd)
                what = ("another hsttune run is writing " + self.shown if e.errno in
                        (errno.EWOULDBLOCK, errno.EACCES) else f"cannot lock: {e.strerror}")
                raise OutError(f"{self.shown}: --out: {what} (expected one run at a time per "
                               f"results folder; its lock: {self.lock})") from None
            try:  # its last holder may have removed the lock file meanwhile
                if os.stat(self.lock).st_ino == os.fstat(fd).st_ino:
                    break
            except OSError:
                pass
            os.close(fd)
        self.fd = fd
        try:  # also a probe: a full disk is found before the solve
            os.write(fd, f"{os.getpid()} {self.kind} {self.target}\n".encode())
            os.fsync(fd)
        except OSError as e:
            self.close()
            raise OutError(f"{self.shown}: --out: cannot write in {self.lock.parent}: "
                           f"{e.strerror} (expected a writable folder with free space)") from None

    def check(self) -> None:
        check_folder(self.shown, self.target, self.kind)
        replaceable(self.shown, self.target)

    def close(self) -> None:
        with _signals_held():  # a Ctrl-C here left the lock file behind (1 in 40 runs)
            self._close()

    def _close(self) -> None:
        if self in _OPEN:
            _OPEN.remove(self)
        if self.fd is not None:
            try:
                os.unlink(self.lock)  # while still held: the next run makes its own
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None
        for d in reversed(self.made):  # folders made for a run that wrote nothing
            try:
                d.rmdir()
            except OSError:
                break
        self.made = []

    def __enter__(self) -> "Session":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_OPEN: list[Session] = []


def preflight(out: Path, kind: str, spec_name: str | None = None,
              spec_path: str | None = None) -> Session:
    """Check ``out`` for hsttune ``kind`` and lock it, before any solving (:class:`OutError`).

    A context manager; :func:`results_dir` of the same folder and kind writes under it.
    """
    return Session(Path(out), kind, spec_name, spec_path).open()


@contextmanager
def results_dir(out: Path, kind: str, spec_name: str | None = None,
                spec_path: str | None = None) -> Iterator[Path]:
    """Yield a temporary folder; on success it becomes ``kind``'s results at ``out``.

    ``out``: the ``--out`` (for pareto the folder holding ``pareto/``); its
    :func:`preflight` session, or one for the block.  Until the swap ``out``
    stays as it was; an :class:`OSError` (disk full, ...) becomes an :class:`OutError`.
    """
    probe = Session(Path(out), kind, spec_name, spec_path)
    s = next((x for x in _OPEN if x.kind == kind and x.target == probe.target), None)
    own = s is None
    if own:
        s = probe.open()
    committed = len(COMMITTED)
    tmp = None
    try:
        tmp = _mkdtemp(s.target, "new", kind)
        yield tmp
        s.check()  # again, under the lock: the folder may have changed during the solve
        k = KINDS[kind]
        for o in k.others:  # another command's subfolder (pareto/), under the lock
            if not os.path.lexists(tmp / o) and os.path.lexists(s.target / o):
                _carry(s.target / o, tmp / o)
        files = sorted(str(p.relative_to(tmp).as_posix()) for p in tmp.rglob("*")
                       if p.is_file() and p.name not in (MARKER, TEMP_MARKER)
                       and p.relative_to(tmp).parts[0] not in k.others)
        path = s.spec["path"] if spec_path is None else str(spec_path)
        spec = {"name": s.spec["name"] if spec_name is None else spec_name, "path": path}
        from hsttune import __version__
        write_json(tmp / MARKER, {"tool": "hsttune", "kind": kind, "spec": spec,
                                  "version": __version__, "files": files})
        _swap(tmp, s.target, s.shown)
    except OSError as e:
        if len(COMMITTED) > committed:
            raise
        what = f"{e.strerror or e}" + (f" ({e.filename})" if e.filename else "")
        raise OutError(f"{s.shown}: --out: cannot write the results, {s.shown} left as it "
                       f"was: {what} (expected a writable folder with free space)") from None
    finally:
        if tmp is not None:
            _remove(tmp)
        if own:
            s.close()
