"""Results directories: checked, locked, staged, swapped in whole, recovered after a crash.

A command that writes a results directory ``--out`` (``run``, ``compare``, ``paper``) goes
through three steps, so that whatever happens ``--out`` holds either the earlier results or
the complete new ones:

1. :func:`claim`, before any work: ``--out`` may be created or replaced (absent, empty or
   earlier swarmsim results), its lock is taken (:mod:`swarmsim.dirlock`: a second writer is
   refused), and what a killed run left beside it is cleaned up (:func:`recover`).
2. :func:`staged` yields a fresh staging directory ``.NAME.swarmsim-XXXXXXXX.partial`` beside
   ``--out`` (the same file system); every file of the run is written there.
3. On success the entries of ``--out`` that swarmsim did not write (a user's notes, figures)
   are hard-linked into the staging directory, the manifest ``.swarmsim.json`` naming
   swarmsim's own files is added, and the two directories are exchanged in one step
   (:func:`swarmsim.exchange.exchange`). Where the OS cannot, the old directory is renamed to
   ``.NAME.swarmsim-XXXXXXXX.old`` and the new one into place; a run killed between the two
   renames leaves the ``.old`` directory, which the next :func:`claim` renames back.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from swarmsim import signals
from swarmsim.dirlock import DirectoryLock, LockHeld
from swarmsim.errors import SwarmsimError
from swarmsim.exchange import exchange

__all__ = [
    "DERIVED_FILES",
    "KNOWN_FILES",
    "MANIFEST",
    "MARKERS",
    "SWEEP_FILES",
    "Contents",
    "check_file_target",
    "claim",
    "contents",
    "recover",
    "release",
    "release_all",
    "staged",
    "will_write",
]

#: The manifest of a results directory: the names swarmsim wrote there (JSON).
MANIFEST = ".swarmsim.json"
#: Files that mark a directory written before manifests existed as swarmsim results
#: (``run``: summary.json, ``compare``: compare.json, ``paper``: report.md).
MARKERS = ("summary.json", "compare.json", "report.md")
#: What ``run``, ``compare`` and ``paper`` wrote into such a directory.
KNOWN_FILES = frozenset(
    {
        *(f"{t}.parquet" for t in ("trajectories", "routes", "positions", "segments", "trips")),
        "events.parquet",
        "summary.json",
        "scenario.toml",
        *("compare.json", "ks.csv", "bands.parquet", "compare.png", "sweep.csv", "sweep.png"),
        *("fig9.png", "fig10.png", "fig11.png", "table1.csv", "claims.csv", "report.md"),
    }
)
#: Files other commands write into a results directory by default (``swarmsim plot DIR``,
#: ``swarmsim rerun DIR``): drawn from its results, so they go when the results are replaced.
DERIVED_FILES = ("levels.png", "recording.rrd")

#: The files of a sweep's directory (``swarmsim sweep``; its manifest.json holds a
#: "fingerprint"), which no other command may overwrite.
SWEEP_FILES = ("manifest.json", "points.csv", "points.parquet")

Notify = Callable[[str], None]

#: Locks this process holds, by resolved directory, with the directories made for them.
_held: dict[Path, tuple[DirectoryLock, list[Path]]] = {}
#: Entries a command will write into a claimed directory after its results are in place
#: (``run --rerun DIR/rec.rrd``): listed in the manifest with the results.
_later: dict[Path, set[str]] = {}


@dataclass(frozen=True)
class Contents:
    """What a directory holds: ``kind`` "empty", "results" or "foreign" (files, but no
    manifest and no marker), the entries swarmsim wrote (``own``) and the others (``user``)."""

    kind: str
    own: tuple[str, ...]
    user: tuple[str, ...]


def contents(where: Path) -> Contents:
    """Sort the entries of the existing directory ``where`` into swarmsim's and a user's."""
    entries = sorted(os.listdir(where))
    listed = _manifest_files(where / MANIFEST)
    if listed is not None:
        own = {*listed, MANIFEST, *DERIVED_FILES}
    elif any(m in entries for m in MARKERS):
        own = {*KNOWN_FILES, *DERIVED_FILES}
    else:
        return Contents("foreign" if entries else "empty", (), tuple(entries))
    return Contents(
        "results",
        tuple(e for e in entries if e in own),
        tuple(e for e in entries if e not in own),
    )


def _manifest_files(path: Path) -> list[str] | None:
    """The file names a manifest lists, or None (no manifest, or one that is not ours)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return files


def check_file_target(path: str | os.PathLike, option: str) -> Path:
    """``path`` as a Path if a command may write a file there; a :class:`SwarmsimError`
    when it is a directory or one of the files of a results directory (what ``run``,
    ``compare``, ``paper`` or ``sweep`` wrote there, its manifest included).

    What is drawn from a results directory (:data:`DERIVED_FILES`, any recording ``*.rrd``)
    may be written again; so may any other name inside it.
    """
    p = Path(path)
    full = p.absolute().parent.resolve() / p.name  # the name itself is replaced, not followed
    if full.is_dir():
        raise SwarmsimError(f"{option} = {str(p)!r}: is a directory; name a file")
    parent = full.parent
    if not parent.is_dir():
        return p
    theirs = _sweep_files(parent)
    if p.name not in theirs:
        state = contents(parent)
        if state.kind == "results":
            theirs = tuple(n for n in state.own if not _drawn_from_results(n))
    if p.name in theirs:
        shown = ", ".join(sorted(theirs)[:4]) + (", ..." if len(theirs) > 4 else "")
        raise SwarmsimError(
            f"{option} = {str(p)!r}: a file of the results in {parent} ({shown}), which it "
            "would overwrite; name another file"
        )
    return p


def _drawn_from_results(name: str) -> bool:
    return name in DERIVED_FILES or name.endswith(".rrd")


def _sweep_files(directory: Path) -> tuple[str, ...]:
    """:data:`SWEEP_FILES` if ``directory`` is a sweep's (its manifest has a fingerprint)."""
    try:
        data = json.loads((directory / SWEEP_FILES[0]).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ()
    return SWEEP_FILES if isinstance(data, dict) and "fingerprint" in data else ()


def _leftover_pattern(name: str) -> re.Pattern[str]:
    # tempfile.mkdtemp's random part: 8 characters of [a-z0-9_]
    return re.compile(rf"\.{re.escape(name)}\.swarmsim-[a-z0-9_]{{8}}\.(partial|old)")


def recover(where: Path, notify: Notify) -> None:
    """Clean up beside ``where`` after a run that was killed (call with the lock held).

    A ``.old`` directory while ``where`` is missing is the earlier results, set aside by a
    swap that was cut between its two renames: renamed back. Every other staging or
    ``.old`` directory of ``where`` belongs to no live run (the lock says so): removed.
    """
    pattern = _leftover_pattern(where.name)
    left = [
        p
        for p in where.parent.iterdir()
        if pattern.fullmatch(p.name) and p.is_dir() and not p.is_symlink()
    ]
    if not where.exists():
        olds = sorted((p for p in left if p.name.endswith(".old")), key=lambda p: p.stat().st_mtime)
        if olds:
            os.rename(olds[-1], where)
            left.remove(olds[-1])
            notify(
                f"{where}: restored the earlier results from {olds[-1].name}, where a run "
                "killed while putting its own in place had left them"
            )
    for p in left:
        shutil.rmtree(p, ignore_errors=True)
    if left:
        notify(
            f"{where.parent}: removed {len(left)} staging "
            f"director{'y' if len(left) == 1 else 'ies'} left by a run that was killed "
            f"({', '.join(sorted(p.name for p in left))})"
        )


def claim(target: str | os.PathLike, notify: Notify) -> Path:
    """Check that ``target`` may be created or replaced, lock it for this process and
    clean up after killed runs; a :class:`SwarmsimError` saying why not.

    ``target`` must be absent, empty or earlier swarmsim results, and not the working
    directory or one above it. Claiming a directory this process holds is a no-op (beyond the
    checks). The lock is held until :func:`release` (or the process ends).
    """
    shown = Path(target)
    where = shown.expanduser().resolve()
    here = Path.cwd().resolve()
    if where == here or where in here.parents:
        raise SwarmsimError(
            f"--out {shown}: is the current directory or above it; name a new results directory"
        )
    if where.exists() and not where.is_dir():
        raise SwarmsimError(f"--out {shown}: exists and is not a directory")
    if where not in _held:
        _lock(shown, where)
        try:
            recover(where, notify)
        except BaseException:
            release(where)
            raise
    try:
        if where.exists() and contents(where).kind == "foreign":
            raise SwarmsimError(
                f"--out {shown}: exists and holds files that are not swarmsim results (no "
                f"{' / '.join(MARKERS)}); name a new or empty directory"
            )
    except BaseException:
        release(where)
        raise
    return shown


def _lock(shown: Path, where: Path) -> None:
    created = [d for d in where.parents if not d.exists()]  # deepest first
    lock = DirectoryLock(where)
    try:
        where.parent.mkdir(parents=True, exist_ok=True)
        lock.acquire()
    except LockHeld as exc:
        _remove_empty(created)
        who = f"process {exc.pid}" if exc.pid is not None else "another process"
        raise SwarmsimError(
            f"--out {shown}: another swarmsim run ({who}) is writing it; wait for it to "
            "finish or name another directory"
        ) from None
    except OSError as exc:
        _remove_empty(created)
        raise SwarmsimError(
            f"--out {shown}: cannot write beside it in {where.parent} "
            f"({exc.strerror or exc}); name a writable place"
        ) from None
    _held[where] = (lock, created)


def will_write(target: str | os.PathLike, path: str | os.PathLike) -> None:
    """Say that ``path`` will be written once the results of the claimed directory
    ``target`` are in place (a recording inside it): its entry in ``target`` is then
    swarmsim's (it goes when the results are next replaced), unless it is a user's folder
    that is there now (kept, as it was). Nothing happens for a path outside ``target``."""
    where = Path(target).expanduser().resolve()
    full = Path(path).absolute().parent.resolve() / Path(path).name
    if not full.is_relative_to(where) or full == where:
        return
    top = full.relative_to(where).parts[0]
    if where.exists() and top in contents(where).user:
        return
    _later.setdefault(where, set()).add(top)


def release(target: str | os.PathLike) -> None:
    """Let go of the lock on ``target`` (if held) and remove directories made for it that
    stayed empty."""
    _later.pop(Path(target).expanduser().resolve(), None)
    held = _held.pop(Path(target).expanduser().resolve(), None)
    if held is not None:
        lock, created = held
        lock.release()
        _remove_empty(created)


def release_all() -> None:
    """Let go of every lock this process holds (the command's last step)."""
    for where in list(_held):
        release(where)


def _remove_empty(directories: Iterable[Path]) -> None:
    for d in directories:  # deepest first; only empty ones go
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def staged(target: str | os.PathLike, notify: Notify) -> Iterator[Path]:
    """A fresh staging directory beside ``target`` that replaces it when the body succeeds.

    ``target`` is claimed (:func:`claim`) if it is not yet, and then released at the end
    (one claimed before stays held: the command may write more, see :func:`will_write`). A body
    that fails or is interrupted leaves ``target`` as it was and the staging directory
    removed; an :class:`OSError` while writing (a full disk, a read-only file system) becomes
    a :class:`SwarmsimError` naming it.
    """
    owned = Path(target).expanduser().resolve() not in _held
    shown = claim(target, notify)
    where = shown.expanduser().resolve()
    stage: Path | None = None
    try:
        stage = Path(
            tempfile.mkdtemp(prefix=f".{where.name}.swarmsim-", suffix=".partial", dir=where.parent)
        )
        yield stage
        with signals.deferred():  # the few renames below are not cut half-way by Ctrl-C
            _commit(stage, where, shown, notify)
    except BrokenPipeError:
        raise
    except OSError as exc:
        raise SwarmsimError(
            f"--out {shown}: could not write the results ({_describe(exc)}); "
            f"{'the earlier results are unchanged' if where.exists() else 'nothing was written'}"
        ) from None
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)
        if owned:
            release(where)


def _describe(exc: OSError) -> str:
    what = exc.strerror or str(exc)
    return f"{what}: {exc.filename}" if exc.filename else what


def _commit(stage: Path, where: Path, shown: Path, notify: Notify) -> None:
    """Put ``stage`` in the place of ``where``, keeping the user's entries of ``where``."""
    written = sorted(os.listdir(stage))
    user: tuple[str, ...] = ()
    if where.exists():
        now = contents(where)
        if now.kind == "foreign":  # changed during the run (its markers were removed)
            raise SwarmsimError(
                f"--out {shown}: no longer holds swarmsim results (its {' / '.join(MARKERS)} "
                "went during the run); nothing was changed, name a new or empty directory"
            )
        user = now.user
        clash = sorted(set(user) & set(written))
        if clash:
            raise SwarmsimError(
                f"--out {shown}: holds {clash[0]}, which swarmsim did not write and this run "
                "writes too; move it away and run again (nothing was changed)"
            )
        for name in user:
            _link_tree(where / name, stage / name)
    later = sorted(_later.get(where, set()) - set(written) - set(user))
    manifest = {"written_by": "swarmsim", "files": written + later}
    (stage / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(stage, 0o777 & ~umask)  # mkdtemp makes it 0700; results are ordinary folders
    if not where.exists():
        os.rename(stage, where)
    elif not exchange(stage, where):  # two renames, recoverable by recover()
        old = stage.with_name(stage.name.removesuffix(".partial") + ".old")
        os.rename(where, old)
        os.rename(stage, where)
        os.rename(old, stage)  # the name the caller removes; a .old is always complete
    if user:
        notify(
            f"{shown}: kept {len(user)} entr{'y' if len(user) == 1 else 'ies'} that swarmsim "
            f"did not write: {', '.join(user[:5])}{', ...' if len(user) > 5 else ''}"
        )


def _link_tree(src: Path, dst: Path) -> None:
    """``src`` (a file, link or folder) at ``dst`` too: hard links where possible, copies
    where not (the data is then in both places until the old directory is removed)."""
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
    elif src.is_dir():
        shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy)
    else:
        _link_or_copy(src, dst)


def _link_or_copy(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)
