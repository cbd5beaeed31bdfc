"""Which folders are hsttune's results, of which command: the marker, the manifest, and the
folders written before the marker existed (by their key file and names).

:mod:`hsttune.show.outputs` writes a results folder only where :func:`check_folder`
allows it: a new or empty folder, or one holding only what the same command writes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path

MARKER = ".hsttune.json"


class OutError(Exception):
    """An unusable ``--out``: one line ``PATH: --out: ... (expected ...)``, exit status 2."""


@dataclass(frozen=True)
class Kind:
    """What a command writes into its results folder."""
    name: str
    files: tuple[str, ...]  # patterns of the files it writes at the top
    dirs: dict[str, tuple[str, ...]] = field(default_factory=dict)  # subfolder -> its files
    others: tuple[str, ...] = ()  # subfolders another command owns: carried over
    sub: str | None = None  # written at OUT/sub, OUT being a folder of kind `host`
    host: str | None = None

    def names(self) -> str:
        return ", ".join([*self.files, *(f"{d}/" for d in self.dirs),
                          *(f"{o}/ (hsttune pareto's)" for o in self.others)])

    a = property(lambda self: ("an " if self.name[0] in "aeiou" else "a ") + self.name)


# the figures a tune, synth or analyze folder holds (hsttune.show.report): by name, so
# that a folder with a marker-less design.json and a user's own pictures is not taken
# for one of ours (a user's photo.png beside such a design.json was deleted)
FIGURES = ("bode_loop.png", "disturbance_response.png", "nichols.png", "time_response.png")
KINDS = {
    "tune": Kind("tune", ("design.json", "timings.json", "report.md", *FIGURES,
                          "coefficients.csv", "coefficients.h"), others=("pareto",)),
    "pareto": Kind("pareto", ("README.md", "*.json", "*.csv", "*.png"),
                   {"knee-*": ("design.json", "*.png")}, sub="pareto", host="tune"),
    "synth": Kind("synth", ("design.json", "report.md", *FIGURES)),
    "analyze": Kind("analyze", ("metrics.json", "report.md", *FIGURES)),
}
# the keys hsttune writes in a design.json (tune, synth, a knee's) and a metrics.json
# (analyze: the published designs): a marker-less folder is ours only with them
DESIGN_KEYS = frozenset({"spec", "parameters", "controller", "metrics"})
METRICS_KEYS = frozenset({"original", "classical", "hinf"})


def _expect(k: Kind) -> str:
    return (f"expected a new or empty folder, or one holding only what hsttune {k.name} "
            f"writes: {k.names()}")


def _few(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")


def load_json(path: Path) -> dict | None:
    """A JSON object from a regular file of at most 1 MiB, else None."""
    try:
        if path.is_file() and not path.is_symlink() and path.stat().st_size <= 1 << 20:
            d = json.loads(path.read_text())
            return d if isinstance(d, dict) else None
    except (OSError, ValueError):
        pass
    return None


def read_marker(folder: Path) -> dict | None:
    """The folder's marker; None if it has none; ``{}`` if it is not one hsttune wrote."""
    p = Path(folder) / MARKER
    if not os.path.lexists(p):
        return None
    d = load_json(p) or {}
    ok = (d.get("tool") == "hsttune" and isinstance(d.get("files", []), list)
          and (d.get("kind") in KINDS or isinstance(d.get("temp"), dict)))
    return d if ok else {}


def _guess(folder: Path, names: set[str]) -> str | None:
    """The kind of a folder written before the marker existed, from its key file."""
    if "metrics.json" in names:
        d = load_json(folder / "metrics.json")
        if d is not None and METRICS_KEYS <= d.keys():
            return "analyze"
    if "design.json" in names:
        d = load_json(folder / "design.json")
        if d is None or not DESIGN_KEYS <= d.keys() or "pareto" in d:
            return None  # not ours, or a knee's of a front (pareto's own folder)
        return "synth" if "synthesis" in d else "tune"
    readme = folder / "README.md"
    if "README.md" in names and readme.is_file() and not readme.is_symlink():
        with open(readme, "rb") as f:
            return "pareto" if f.read(64).startswith(b"# Pareto fronts of") else None
    return None


def _plain(e: os.DirEntry, pats: tuple[str, ...]) -> bool:
    return (not e.name.startswith(".") and e.is_file(follow_symlinks=False)
            and any(fnmatchcase(e.name, p) for p in pats))


def _legacy_foreign(folder: Path, k: Kind) -> list[str]:
    """Entries of a marker-less folder that are not names ``k`` writes."""
    bad = []
    for e in sorted(os.scandir(folder), key=lambda e: e.name):
        if (e.name in k.others and e.is_dir()) or _plain(e, k.files):
            continue
        pats = next((v for p, v in k.dirs.items() if fnmatchcase(e.name, p)), None)
        if pats is not None and e.is_dir(follow_symlinks=False):
            bad += [f"{e.name}/{f.name}" for f in os.scandir(e.path) if not _plain(f, pats)]
            continue
        bad.append(e.name + ("/" if e.is_dir(follow_symlinks=False) else ""))
    return bad


def _manifest_foreign(folder: Path, k: Kind, files: set[str], rel: str = "") -> list[str]:
    """Entries not in the manifest ``files`` (relative paths), nor owned by another command."""
    bad = []
    for e in sorted(os.scandir(folder), key=lambda e: e.name):
        r = f"{rel}{e.name}"
        if (not rel and e.name in k.others and e.is_dir()) or r == MARKER:
            pass
        elif e.is_dir(follow_symlinks=False):
            if any(f.startswith(r + "/") for f in files):
                bad += _manifest_foreign(Path(e.path), k, files, r + "/")
            else:
                bad.append(r + "/")
        elif not (r in files and e.is_file(follow_symlinks=False)):
            bad.append(r)
    return bad


def _inside(shown: str, folder: Path, kind: str) -> None:
    """Refuse ``folder`` inside another results folder (a marked one among its parents):
    ``tune --out R/pareto/knee-x`` replaced a knee of R's fronts.  Only ``kind``'s own
    place in its host (pareto/ of a tune folder) is inside one."""
    k = KINDS[kind]
    for up in folder.parents:
        m = read_marker(up)
        if not m or m.get("kind") not in KINDS:
            continue
        if up == folder.parent and folder.name == k.sub and m["kind"] == k.host:
            continue
        raise OutError(f"{shown}: --out: is inside {up}, a results folder of hsttune "
                       f"{m['kind']} (expected a folder outside other results folders)")


def check_folder(shown: str, folder: Path, kind: str) -> None:
    """Raise :class:`OutError` unless hsttune ``kind`` may replace ``folder``."""
    k = KINDS[kind]
    _inside(shown, folder, kind)
    if not os.path.lexists(folder):
        return
    if folder.is_symlink() or not folder.is_dir():
        raise OutError(f"{shown}: --out: exists and is not a folder ({_expect(k)})")
    try:
        names = set(os.listdir(folder))
        if not names:
            return
        m = read_marker(folder)
        if m == {} or (m is not None and "temp" in m):
            raise OutError(f"{shown}: --out: holds a {MARKER} that hsttune did not write "
                           f"({_expect(k)})")
        other = m["kind"] if m else _guess(folder, names)
        if m is None and other is None and names <= set(k.others):
            other = kind  # only what another command wrote (pareto/ before any tune)
        if other is not None and other != kind:
            raise OutError(f"{shown}: --out: is a results folder of hsttune {other}, not of "
                           f"hsttune {kind} ({_expect(k)})")
        if m:
            bad = _manifest_foreign(folder, k, {f for f in m["files"] if isinstance(f, str)})
            if bad:
                raise OutError(f"{shown}: --out: holds {_few(bad)}, not written by hsttune "
                               f"{kind} (expected only the files its {MARKER} lists: move the "
                               "others away first)")
            return
        bad = _legacy_foreign(folder, k)
        if bad or other is None:
            raise OutError(f"{shown}: --out: exists and is not {k.a} results folder: holds "
                           f"{_few(bad or sorted(names))} ({_expect(k)})")
    except OSError as e:
        raise OutError(f"{shown}: --out: cannot be read: {e.strerror} ({_expect(k)})") from None
