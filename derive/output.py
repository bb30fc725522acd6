"""Where commands write: output folders and files that the generator made, and nothing else.

The rule, for every command: a folder is written only when it does not exist yet, is empty, or
was made by this generator (it holds our ``manifest.json``, whose ``made_by`` field is
:data:`MARKER`, and nothing besides the files that manifest lists and the subfolders it declares,
each of them ours in turn).  A single file (``--csv``, ``--plot``, ``--toml``, ``--json``) is
written only when it does not exist yet or was written by us (each writer says how to recognise
its own files).  Anything else is refused with :class:`OutputRefused`, which names the path and
the reason, before anything on disk changes; the command line turns it into exit status 2.

A folder is written whole: into a temporary folder beside it, then swapped in by one atomic
``renameat2(RENAME_EXCHANGE)`` (Linux), so that a crash at any moment leaves either the old tree or
the new one.  The temporary names start with ``.<name>.derive-tmp-``; a later run removes the ones
a crash left behind.  Files and folders get the user's umask, as a compiler's output does.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import fcntl
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

from .errors import UsageError

MARKER = "tricept-derive"
MANIFEST = "manifest.json"
_TMP_INFIX = ".derive-tmp-"


class OutputRefused(UsageError):
    """A path a command may not write; the message names it and says why."""

    def __init__(self, option: str, path: Path, reason: str):
        self.option, self.path, self.reason = option, Path(path), reason
        super().__init__(f"{option} {path}: {reason}")


# --- what is ours ---------------------------------------------------------------------------------

def manifest_of(folder: Path) -> dict | None:
    """The folder's manifest when it is one of ours (made_by, or the generator field of older
    versions of this tool), else None."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict):
        return None
    legacy = str(data.get("generator", "")).startswith("derive ") or "drawn_from" in data
    return data if data.get("made_by") == MARKER or legacy else None


def foreign_entries(folder: Path) -> list[str]:
    """What in ``folder`` our manifest does not account for (empty when the folder is ours).
    Bytecode caches next to a generated Python module are accounted for."""
    folder = Path(folder)
    man = manifest_of(folder)
    if man is None:
        return [MANIFEST + " (missing, or not written by this generator)"]
    listed = set(man.get("files", {})) | {MANIFEST}
    prefixes = {Path(p).parents[i].as_posix() for p in listed for i in range(len(Path(p).parents) - 1)}
    foreign = []
    for entry in sorted(folder.iterdir()):
        foreign += _foreign(folder, entry, listed, prefixes)
    return foreign


def _foreign(root: Path, entry: Path, listed: set, prefixes: set) -> list[str]:
    rel = entry.relative_to(root).as_posix()
    if entry.is_symlink():
        return [rel]
    if entry.is_dir():
        if entry.name == "__pycache__":
            return [f"{rel}/{p.name}" for p in entry.iterdir() if not (p.is_file() and p.suffix == ".pyc")]
        if rel not in prefixes:
            if manifest_of(entry) is None:
                return [rel + "/"]
            return [f"{rel}/{sub}" for sub in foreign_entries(entry)]
        return [x for child in sorted(entry.iterdir()) for x in _foreign(root, child, listed, prefixes)]
    return [] if rel in listed else [rel]


def edited_by_hand(folder: Path, skip: tuple = ()) -> list[str]:
    """The files of our output folder whose bytes no longer have the SHA-256 that its manifest (or
    an owned subfolder's) records, by relative path: edited by hand since we wrote them.  The
    top-level subfolders ``skip`` are left out."""
    folder = Path(folder)
    man = manifest_of(folder)
    if man is None:
        return []
    edited = set()
    listed = man.get("files", {})
    for rel, digest in (listed.items() if isinstance(listed, dict) else ()):
        path = folder / rel
        if (Path(rel).parts[0] in skip or not (isinstance(digest, str) and len(digest) == 64)
                or path.is_symlink() or not path.is_file()):
            continue
        if hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            edited.add(rel)
    for sub in sorted(folder.iterdir()):
        if sub.is_dir() and not sub.is_symlink() and sub.name not in skip:
            edited |= {f"{sub.name}/{rel}" for rel in edited_by_hand(sub)}
    return sorted(edited)


# --- refusing ------------------------------------------------------------------------------------

def check_folder(out: Path, option: str = "--out", protected: dict | None = None) -> Path:
    """The absolute path of ``out`` when a command may replace it whole; else OutputRefused.

    ``protected`` maps a description to a path (the geometry file, the package) whose folders must
    never be replaced: ``out`` may be neither that path nor one of its ancestors."""
    path = Path(os.path.abspath(out))
    _check_parents(path, option)
    if path == Path(path.anchor):
        raise OutputRefused(option, out, "is the root folder")
    if path in (Path(os.path.abspath(Path.home())), Path.home().resolve()):
        raise OutputRefused(option, out, "is the home folder")
    if path.is_symlink():
        raise OutputRefused(option, out, "is a symbolic link (not replaced)")
    if path.is_dir() and (path / ".git").exists():
        raise OutputRefused(option, out, "holds .git (a repository is never replaced)")
    for what, p in (protected or {}).items():
        p = Path(os.path.abspath(p))
        if path == p or path in p.parents:
            raise OutputRefused(option, out, f"holds {what} {p} (an output folder is replaced whole)")
    if not path.exists():
        return path
    if not path.is_dir():
        raise OutputRefused(option, out, "is a file, not a folder")
    if not any(path.iterdir()):
        return path
    if manifest_of(path) is None:
        raise OutputRefused(option, out, "is not empty and was not made by this generator (no manifest.json "
                                         "of ours); choose a new or empty folder")
    foreign = foreign_entries(path)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise OutputRefused(option, out, f"holds files this generator did not make ({shown}); "
                                         "move them away or choose another folder")
    return path


def check_file(path: Path, option: str, ours: Callable[[bytes], bool]) -> Path:
    """The absolute path of a file a command may write: new, or recognised by ``ours``."""
    target = Path(os.path.abspath(path))
    _check_parents(target, option)
    if target.is_symlink():
        raise OutputRefused(option, path, "is a symbolic link (not replaced)")
    if target.is_dir():
        raise OutputRefused(option, path, "is a folder, not a file")
    if target.exists():
        try:
            data = target.read_bytes()
        except OSError as exc:
            raise OutputRefused(option, path, f"cannot be read ({exc.strerror})") from None
        if not ours(data):
            raise OutputRefused(option, path, "exists and was not written by this command; choose another "
                                              "path or remove it")
    return target


def _check_parents(path: Path, option: str) -> None:
    for parent in reversed(path.parents):
        if parent.exists() and not parent.is_dir():
            raise OutputRefused(option, path, f"lies below {parent}, which is a file")


# --- writing -------------------------------------------------------------------------------------

def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def _locked(folder: Path):
    """An exclusive lock on ``folder`` (flock on its descriptor), so that two runs writing beside
    each other never take each other's temporary folder for a crash's leftover."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)


def _leftovers(parent: Path, name: str) -> None:
    for stray in parent.glob(f".{name}{_TMP_INFIX}*"):
        if stray.is_dir() and not stray.is_symlink():
            shutil.rmtree(stray, ignore_errors=True)
        else:
            stray.unlink(missing_ok=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:
        return False
    at_fdcwd, rename_exchange = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    if err in (38, 22, 95):          # ENOSYS, EINVAL, EOPNOTSUPP: the kernel or file system lacks it
        return False
    raise OSError(err, os.strerror(err), str(b))


def as_bytes(content: str | bytes) -> bytes:
    """A generated file's bytes on disk (text is UTF-8 with LF line ends)."""
    return content if isinstance(content, bytes) else content.encode("utf-8")


def write_tree(files: dict[str, str | bytes], out: Path, keep: tuple = (), option: str = "--out",
               protected: dict | None = None) -> None:
    """Replace the folder ``out`` by ``files`` ({relative path: content}), after
    :func:`check_folder`.  The subfolders named in ``keep`` (owned by another command) are carried
    over from the old ``out``.  On any failure ``out`` is left as it was."""
    out = check_folder(out, option, protected)
    out.parent.mkdir(parents=True, exist_ok=True)
    with _locked(out.parent):
        _leftovers(out.parent, out.name)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP_INFIX}", dir=out.parent))
        try:
            os.chmod(tmp, 0o777 & ~_umask())
            for rel, content in files.items():
                path = tmp / rel
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(as_bytes(content))
            for sub in keep:
                if (out / sub).is_dir() and not (tmp / sub).exists():
                    shutil.copytree(out / sub, tmp / sub, symlinks=True)
            if out.exists():
                if not _exchange(tmp, out):
                    _swap_by_renames(tmp, out)
            else:
                os.rename(tmp, out)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)


def _swap_by_renames(tmp: Path, out: Path) -> None:
    """Where no atomic exchange exists: two renames (a crash between them leaves the old tree
    under a temporary name, which the next run removes)."""
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP_INFIX}", dir=out.parent))
    os.rmdir(old)
    os.rename(out, old)
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        raise
    os.rename(old, tmp)


def write_file(path: Path, content: str | bytes, option: str, ours: Callable[[bytes], bool]) -> None:
    """Write one file after :func:`check_file`: beside it under a temporary name, then renamed."""
    target = check_file(path, option, ours)
    target.parent.mkdir(parents=True, exist_ok=True)
    with _locked(target.parent):
        _leftovers(target.parent, target.name)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}{_TMP_INFIX}", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(as_bytes(content))
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)


def differences(files: dict[str, str | bytes], folder: Path, skip: tuple = ()) -> list[str]:
    """Paths where ``folder`` differs from ``files`` (missing, extra or changed), outside the
    top-level subfolders ``skip``."""
    on_disk = read_tree(folder, skip=skip)
    fresh = {p: as_bytes(t) for p, t in files.items()}
    return sorted(p for p in set(on_disk) | set(fresh) if on_disk.get(p) != fresh.get(p))


def read_tree(folder: Path, skip: tuple = ()) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, except in the top-level subfolders ``skip``
    and bytecode caches."""
    folder = Path(folder)
    if not folder.is_dir():
        return {}
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder)
        if p.is_file() and "__pycache__" not in p.parts and rel.parts[0] not in skip:
            out[rel.as_posix()] = p.read_bytes()
    return out
