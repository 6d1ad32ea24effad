"""Result files and result sets.

Each file is written atomically (a temporary file in the same folder, then a
rename), and each command's set of files is staged in a folder beside the
target and swapped in whole (:func:`result_sets`), under a lock.
"""
from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import fnmatch
import io
import json
import os
import re
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from fdsim.errors import FdsimError

try:
    import fcntl
except ImportError:                 # not POSIX: result sets are still staged and swapped, without a lock
    fcntl = None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Result files get the usual permissions (0666 less the umask), not mkstemp's 0600.
_FILE_MODE = 0o666 & ~_umask()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (temporary file then rename), creating parent folders.

    The file gets the usual permissions (0666 less the umask); on any error the
    temporary file is removed and ``path`` is left unchanged."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError) and exc.filename is None:   # a full disk names no file: name it
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise


#: The files of each result set a command writes into ``<out>/<scenario>/``.
#: A command replaces its own set whole (no stale file from an earlier run
#: survives) and carries the other sets over unchanged.
MDF_FILES = ("mdf.csv", "mdf_mission.csv")
#: ``fdsim mdf`` also writes the isolability matrix (fdsim.analysis.isolability).
ISOLABILITY_FILES = ("isolability.csv",)
STUDY_FILES = ("per_step.csv", "false_alarm.csv", "detection.csv", "confusion.csv", "power.csv",
               "summary.json", "comparison.csv", "comparison_per_step.csv")
FIGURE_FILES = ("figures",)


#: Staging folders are named with this prefix, beside the results they replace.
STAGE_PREFIX = ".fdsim-stage-"


#: In every result folder fdsim writes, the list of the files it wrote there (one
#: relative path a line).  What is listed, fdsim may replace; what is not, it refuses
#: to delete.  The same file in a base folder lists the file entries (``REPORT.md``).
MANIFEST = ".fdsim-manifest"
#: Files that fdsim writes, for result folders of versions before the manifest.
_KNOWN = ("*.csv", "summary.json", "*.toml", "*.json", "figures/*.png", "figures/*.pdf", "design/*", "REPORT.md")


class NotOurs(FdsimError):
    """A path where fdsim would write holds something fdsim did not write."""


def _read_manifest(folder: Path) -> set[str] | None:
    try:
        text = (folder / MANIFEST).read_text(encoding="utf-8")
    except (FileNotFoundError, NotADirectoryError):
        return None
    return {line for line in text.splitlines() if line}


def _files_below(folder: Path) -> list[str]:
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        dirs[:] = [d for d in dirs if not d.startswith(".")]
        out += [(rel / f).as_posix() for f in files if not f.startswith(".")]
        if not files and not dirs and rel != Path("."):
            out.append(rel.as_posix() + "/")           # an empty folder
    return sorted(out)


def _owned(folder: Path, rel: str, manifest: set[str] | None) -> bool:
    """Whether fdsim wrote ``folder/rel``: listed in the manifest, or (a folder of an
    earlier version, without one) of a name fdsim writes.  An empty folder loses nothing."""
    if rel.endswith("/"):
        return True
    if manifest is not None:
        return rel in manifest
    return any(fnmatch.fnmatchcase(rel, p) for p in _KNOWN)


def _refuse(path: Path, what: str) -> None:
    raise NotOurs(f"{shown(path)} {what}, which fdsim did not write; refusing to replace it (move it away or "
                  f"choose another --out)")


def check_replaceable(base: Path, name: str, carry: tuple[str, ...] | None) -> None:
    """Refuse to write the entry ``base/name`` over anything fdsim did not write: a
    file where a result folder goes (or the reverse), or, in a result folder, a file
    that the new set would remove (``carry``: the patterns the new set replaces;
    ``None``: everything)."""
    target = base / name
    if not (target.exists() or target.is_symlink()):
        return
    if Path(name).suffix:                                   # a file entry, e.g. REPORT.md
        if target.is_dir() and not target.is_symlink():
            _refuse(target, "is a folder")
        listed = _read_manifest(base)
        if listed is not None and name in listed:
            return
        if listed is None and name == "REPORT.md" and target.is_file():
            with open(target, "rb") as fh:
                if fh.read(64).startswith(b"# "):
                    return
        _refuse(target, "is a file")
    if target.is_symlink() or not target.is_dir():
        _refuse(target, "is a file, not a result folder")
    manifest = _read_manifest(target)
    for rel in _files_below(target):
        gone = carry is None or _matches(rel.rstrip("/"), carry)
        if gone and not _owned(target, rel, manifest):
            _refuse(target / rel, "is in the result folder")


def _write_manifest(stage_dir: Path, foreign: set[str]) -> None:
    """List what fdsim wrote in ``stage_dir``: every file but the carried ``foreign`` ones."""
    files = [f for f in _files_below(stage_dir) if f not in foreign and not f.endswith("/")]
    atomic_write_text(stage_dir / MANIFEST, "".join(f + "\n" for f in files))


def shown(path) -> Path:
    """The path a staged result file will have once its set is swapped in: the
    one to name in messages."""
    parts = [p for p in Path(path).parts if not p.startswith(STAGE_PREFIX)]
    return Path(*parts) if parts else Path(".")


def shown_text(text: str) -> str:
    """``text`` with every staging folder left out of the paths it names."""
    return re.sub(re.escape(os.sep + STAGE_PREFIX) + r"[^" + re.escape(os.sep) + r"\s]*", "", text)


class OutputLocked(FdsimError):
    """Another command is writing the same result folder."""


def _lock_path(base: Path, name: str) -> Path:
    return base / f".{name}.lock"


def _lock(base: Path, name: str) -> int:
    """An exclusive ``flock`` on ``base/.name.lock`` (created, removed on release);
    :class:`OutputLocked` when another process, or another command of this one,
    holds it."""
    path = _lock_path(base, name)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
        if fcntl is None:
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputLocked(f"{base / name} is being written by another fdsim command (lock file {path.name}); "
                               f"wait until it has finished, or use another --out") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)            # the previous holder removed the file meanwhile: lock the new one


def _unlock(base: Path, name: str, fd: int) -> None:
    try:
        os.unlink(_lock_path(base, name))
    except FileNotFoundError:
        pass
    os.close(fd)


def _matches(rel: str, patterns) -> bool:
    top = rel.split("/", 1)[0]
    return any(fnmatch.fnmatchcase(rel, p) or fnmatch.fnmatchcase(top, p) for p in patterns)


def _carry_over(old: Path, new: Path, replaces) -> set[str]:
    """Hard-link (or copy) the files of ``old`` into ``new``, except those the
    new set replaces and temporary files of an interrupted write.  Returns the
    carried files that fdsim did not write (they stay off the new manifest)."""
    manifest = _read_manifest(old)
    foreign = set()
    for root, dirs, files in os.walk(old):
        rel_root = Path(root).relative_to(old)
        dirs[:] = [d for d in dirs if not d.startswith(".") and not _matches((rel_root / d).as_posix(), replaces)]
        (new / rel_root).mkdir(parents=True, exist_ok=True)
        for f in files:
            rel = (rel_root / f).as_posix()
            if f.startswith(".") or _matches(rel, replaces):
                continue
            try:
                os.link(Path(root) / f, new / rel)
            except OSError:
                shutil.copy2(Path(root) / f, new / rel)
            if not _owned(old, rel, manifest):
                foreign.add(rel)
    return foreign


def _libc_renameat2():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _libc_renameat2() if sys.platform.startswith("linux") else None
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def exchange(a: Path, b: Path) -> None:
    """Swap two existing paths in one atomic step (Linux ``renameat2``); elsewhere,
    or where the file system refuses, by three renames."""
    if _RENAMEAT2 is not None:
        if _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.EINVAL, errno.ENOSYS, errno.EPERM, errno.ENOTSUP):
            raise OSError(err, os.strerror(err), str(b))
    tmp = a.with_name(a.name + ".swap")
    os.rename(b, tmp)
    try:
        os.rename(a, b)
    except BaseException:
        os.rename(tmp, b)
        raise
    os.rename(tmp, a)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except FileNotFoundError:
            pass


def _commit(stage: Path, base: Path, names) -> None:
    """Move every ``stage/name`` to ``base/name`` (exchanging with an existing
    one), signals held back.  If anything fails, or a signal has arrived at any
    point of the command, every step is undone: the old sets stay.  Once done, a
    signal no longer interrupts (the results are complete)."""
    from fdsim import _signals  # deferred: the command line loads this module before any numerical one

    with _signals.deferred() as pending:
        if pending():
            raise _signals.Interruption(_signals.received() or signal.SIGINT)
        done = []
        try:
            for name in names:
                new, target = stage / name, base / name
                if not (new.exists() or new.is_symlink()):
                    if target.exists():          # the set no longer has this entry: retire it
                        os.rename(target, new)
                        done.append((name, "retired"))
                    continue
                if target.exists() or target.is_symlink():
                    exchange(new, target)
                    done.append((name, "exchanged"))
                else:
                    os.rename(new, target)
                    done.append((name, "moved"))
            if pending():
                raise _signals.Interruption(_signals.received() or signal.SIGINT)
        except BaseException:
            for name, how in reversed(done):
                new, target = stage / name, base / name
                if how == "exchanged":
                    exchange(new, target)
                else:
                    os.rename(target, new) if how == "moved" else os.rename(new, target)
            raise
        _signals.mark_committed()
        _remove(stage)                           # now holds the old sets


@contextlib.contextmanager
def result_sets(base: Path, names, carry: dict | None = None):
    """Stage result folders (or files) ``base/name`` and swap them in whole.

    Yields a staging folder beside them (``base/.fdsim-stage-*``); write
    ``stage/name`` for each name.  On success every entry replaces its old self
    in one step each, with SIGINT and SIGTERM held back, so that ``base`` holds
    either the old sets or the new ones, never a mix.  ``carry[name]`` (for a
    folder) lists the file names or patterns the new set replaces: the other
    files of the old folder are carried over; without an entry, nothing is.
    A lock file ``base/.name.lock`` per entry keeps a second command off the
    same results (:class:`OutputLocked`).  On failure, or Ctrl-C, the staging
    folder is removed, the old sets stay, and folders this created are removed
    again while empty.  ``OSError`` (unwritable folder) is raised before any
    work is done.
    """
    base = Path(base)
    names = list(dict.fromkeys(names))
    for name in names:
        if not name or name in (".", "..") or "/" in name or os.sep in name:
            raise FdsimError(f"a result name must be a plain folder or file name, got {name!r}")
    created = []
    p = base
    while not p.exists():
        created.append(p)
        p = p.parent
    locks: list[tuple[str, int]] = []
    stage = None
    try:
        base.mkdir(parents=True, exist_ok=True)
        for name in sorted(names):
            locks.append((name, _lock(base, name)))
        for leftover in base.glob(STAGE_PREFIX + "*"):
            # a staging folder of a killed command; harmless, and ours while locked
            if any((leftover / n).exists() for n in names):
                _remove(leftover)
        for name in names:
            c = (carry or {}).get(name)
            check_replaceable(base, name, None if c is None else tuple(c))
        stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=base))
        foreign: dict[str, set[str]] = {}
        for name, replaces in (carry or {}).items():
            old = base / name
            if old.is_dir():
                foreign[name] = _carry_over(old, stage / name, tuple(replaces))
        yield stage
        for name in names:
            if (stage / name).is_dir() and not (stage / name).is_symlink():
                _write_manifest(stage / name, foreign.get(name, set()))
        files = [n for n in names if (stage / n).is_file()]
        _commit(stage, base, names)
        if files:
            listed = _read_manifest(base) or set()
            atomic_write_text(base / MANIFEST, "".join(f + "\n" for f in sorted(listed | set(files))))
        stage = None
    except BaseException:
        if stage is not None:
            _remove(stage)
        for name, fd in reversed(locks):
            _unlock(base, name, fd)
        locks = []
        for d in created:
            try:
                d.rmdir()
            except OSError:
                break
        raise
    finally:
        for name, fd in reversed(locks):
            _unlock(base, name, fd)


@contextlib.contextmanager
def output_dir(path: Path, replaces=()):
    """One result folder ``path``, staged and swapped in whole (see
    :func:`result_sets`).  Yields the staging folder to write into.
    ``replaces``: the file names or patterns of the set being written (those of
    an earlier run that this one does not write again are gone afterwards); the
    other files already in ``path`` are carried over.  ``None``: the folder is
    replaced entirely."""
    if not isinstance(path, (str, os.PathLike)) or not str(path).strip():
        raise FdsimError(f"out must be a folder path, got {path!r}"[:300])
    path = Path(path)
    carry = None if replaces is None else {path.name: tuple(replaces)}
    with result_sets(path.parent, [path.name], carry) as stage:
        (stage / path.name).mkdir(exist_ok=True)
        yield stage / path.name


def inside(base: Path, name: str) -> Path:
    """``base/name``, refusing a name that would leave ``base``."""
    base = Path(base)
    target = base / name
    if name in ("", ".", "..") or Path(name).name != name or target.resolve().parent != base.resolve():
        raise FdsimError(f"the result folder {target} would not be a folder inside {base}")
    return target


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically, encoded as UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_csv(path: Path, frame) -> None:
    """A pandas frame as CSV, with full float precision and a stable format."""
    atomic_write_text(path, frame.to_csv(index=False, float_format="%.10g", lineterminator="\n"))


def _csv_cell(value) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return ""
    if isinstance(value, float) or type(value).__name__.startswith("float"):
        return "%.10g" % value
    return str(value)


def records_csv(rows: list[dict]) -> str:
    """Records (dicts with the same keys, in order of first appearance) as the
    CSV text :func:`write_csv` writes for their DataFrame, without loading
    pandas: floats as ``%.10g``, ``None`` and NaN empty, minimal quoting.  A test
    holds the two byte-identical."""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([_csv_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def write_json(path: Path, obj) -> None:
    """Write ``obj`` to ``path`` atomically as indented JSON (numpy scalars and arrays converted)."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_default) + "\n")


def _default(o):
    import numpy as np  # deferred: the command line loads this module before any numerical one

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_files(folder, files) -> list[Path]:
    """Write ``files`` (name -> a DataFrame for ``.csv``, a document for ``.json``) into
    ``folder``, each atomically; returns the paths, in order."""
    folder = Path(folder)
    paths = []
    for name, content in files.items():
        (write_json if name.endswith(".json") else write_csv)(folder / name, content)
        paths.append(folder / name)
    return paths
