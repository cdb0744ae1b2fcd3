"""Write files so that a reader never sees a half-written one, and only where the guard said.

A file is written under a temporary name in its folder and renamed onto its name when whole.
The folder is opened once and the temporary file made, written and renamed through that
handle, so a folder swapped for a link while a command works cannot redirect the file; for an
output the guard checked (:func:`ul14tools.outputs.approved`) it must still be the folder the
guard saw, else the write is refused.

Only a regular file is ever replaced: a link, a FIFO, a device or a socket where the file
should be is refused, naming it. An output the guard let through as a stream (standard
output, a FIFO, a terminal, an open descriptor) is written in place, appended, never renamed.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
import stat
import sys
import tempfile
import threading
from pathlib import Path

from . import leftovers, outputs

_UMASK_LOCK = threading.Lock()
_PROC_FD = Path("/proc/self/fd")  # where an open folder can be named by its descriptor (Linux)
_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | getattr(os, "O_CLOEXEC", 0)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_HELD: dict[str, int] = {}  # staging folder -> the descriptor that holds its lock (leftovers)


def _current_umask() -> int:
    # The only portable way to read the umask is to set it and put it back.
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _refused(target, why: str) -> outputs.OutputRefused:
    return outputs.OutputRefused([f"refusing to write {target}: {why}; nothing was written"])


class _Folder:
    """An open folder: names in it are reached through its descriptor, not its path."""

    def __init__(self, path: Path, fd: int):
        self.path, self.fd = path, fd

    def kind(self, name: str) -> str | None:
        """What ``name`` is, if it is there and not a regular file (a link is not followed)."""
        try:
            return outputs.mode_kind(os.stat(name, dir_fd=self.fd, follow_symlinks=False).st_mode)
        except FileNotFoundError:
            return None

    def mode(self, name: str) -> int:
        """An existing file keeps its permissions; a new one gets what open() would give it."""
        try:
            return stat.S_IMODE(os.stat(name, dir_fd=self.fd, follow_symlinks=False).st_mode)
        except OSError:
            return 0o666 & ~_current_umask()

    def new_temporary(self, name: str) -> tuple[str, int]:
        """A new temporary file for ``name``, open and locked (:mod:`leftovers`): its name and
        descriptor. The temporaries of killed commands that wrote ``name`` are removed first."""
        leftovers.sweep(self.fd, self.path, re.compile(rf"\.{re.escape(name)}\.[0-9a-f]{{8}}\.tmp"),
                        f"a command writing {self.path / name}", remove_tree)
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
        while True:
            tmp = f".{name}.{secrets.token_hex(4)}.tmp"
            try:
                fd = os.open(tmp, flags, 0o600, dir_fd=self.fd)
            except FileExistsError:
                continue
            leftovers.hold(fd)
            if leftovers.still_named(self.fd, tmp, fd):
                return tmp, fd
            os.close(fd)  # a sweeper removed it before it was locked: make another

    def named(self, name: str) -> Path:
        """A path that reaches ``name`` in this very folder, even if its path was swapped."""
        return _PROC_FD / str(self.fd) / name if _PROC_FD.is_dir() else self.path / name


def _open_folder(target: Path, approval: outputs.Approved | None) -> _Folder:
    """The folder ``target`` goes into, opened; refused when the guard checked another one."""
    real = approval.real if approval is not None else target
    folder = real.parent
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, _DIR_FLAGS)
    if approval is not None:
        held = os.fstat(fd)
        swapped = (held.st_dev, held.st_ino) != approval.folder if approval.folder is not None \
            else os.path.realpath(folder) != str(folder)
        if swapped:
            os.close(fd)
            raise _refused(target, f"its folder {folder} is no longer the one checked when the command "
                                   f"started (it now leads to {os.path.realpath(folder)})")
    return _Folder(folder, fd)


def _check_replaceable(folder: _Folder, name: str, target) -> None:
    kind = folder.kind(name)
    if kind is not None:
        raise _refused(target, f"it is {kind}, not a regular file (ul14 never replaces one)")


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, mode: int | None = None, durable: bool = False):
    """Yield a temporary path beside ``target``; rename it onto ``target`` only on success.

    ``durable``: the file's bytes reach the disk before the rename and the rename before the
    return (fsync of the file, then of its folder), so that after a power loss or a kernel crash
    ``target`` is the old file or the new one whole, never an empty or torn file. Without it a
    reader never sees a half-written file either, but a crash soon after may leave one; the
    files worth that cost are those whose loss loses hours (a training checkpoint).

    The temporary file is made with mode 0600; before the rename it gets ``mode`` if given (a
    private file: 0o600), else the mode the target would have had from a plain ``open()`` (the
    umask), or the target's own mode if it exists.
    A stream output (see the module) is written to a private temporary file first and sent to
    the stream when whole.
    """
    target = Path(target)
    approval = outputs.approved(target)
    if approval is not None and approval.stream:
        with _via_private_file(target) as tmp:
            yield tmp
        return
    folder = _open_folder(target, approval)
    name = (approval.real if approval is not None else target).name
    try:
        _check_replaceable(folder, name, target)
        tmp, held = folder.new_temporary(name)
        try:
            yield folder.named(tmp)
            _check_replaceable(folder, name, target)  # it may have appeared meanwhile
            os.chmod(tmp, folder.mode(name) if mode is None else mode, dir_fd=folder.fd)
            if durable:
                os.fsync(held)  # the file, whichever descriptor wrote it
            os.replace(tmp, name, src_dir_fd=folder.fd, dst_dir_fd=folder.fd)
            if durable:
                os.fsync(folder.fd)  # the rename itself
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp, dir_fd=folder.fd)
            raise
        finally:
            os.close(held)
    finally:
        os.close(folder.fd)


@contextlib.contextmanager
def _via_private_file(target: Path):
    fd, tmp = tempfile.mkstemp(prefix="ul14tools-", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        _send(target, Path(tmp).read_bytes())
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _send(target: Path, data: bytes) -> None:
    """Write ``data`` in place to a stream output: appended, never truncated or renamed over."""
    if str(target) == outputs.STDOUT:
        sys.stdout.flush()
        raw = getattr(sys.stdout, "buffer", None)
        if raw is None:
            sys.stdout.write(data.decode("utf-8"))
        else:
            raw.write(data)
        sys.stdout.flush()
        return
    fd = os.open(target, os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
    with open(fd, "wb") as stream:
        stream.write(data)


def write_text(target: str | os.PathLike, text: str, durable: bool = False) -> None:
    """Atomically write ``text`` (UTF-8) to ``target`` (``durable``: see :func:`atomic_path`)."""
    write_bytes(target, text.encode("utf-8"), durable=durable)


def write_bytes(target: str | os.PathLike, data: bytes, durable: bool = False) -> None:
    """Atomically write ``data`` to ``target`` (a stream output: in place; ``durable``: see
    :func:`atomic_path`)."""
    approval = outputs.approved(target)
    if approval is not None and approval.stream:
        _send(Path(target), data)
        return
    with atomic_path(target, durable=durable) as tmp:
        tmp.write_bytes(data)


def staging_dir(dest: str | os.PathLike, sweep: bool = True) -> Path:
    """A new empty folder beside ``dest``, to be filled and then renamed onto it: named
    ``.<dest name>.<random>.partial`` (see :func:`is_staging_of`), and locked until
    :func:`release` (:mod:`leftovers`). With ``sweep``, the staging folders that killed commands
    left for ``dest`` are removed first (the demo, which keeps its own records, sweeps itself).

    mkdtemp makes it 0700; it gets the mode a plain ``mkdir`` would give it (the umask)."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    parent = os.open(dest.parent, _DIR_FLAGS)
    try:
        if sweep:
            leftovers.sweep(parent, dest.parent, re.compile(rf"\.{re.escape(dest.name)}\.[A-Za-z0-9_]{{8}}\.partial"),
                            f"a command writing {dest}", remove_tree)
        while True:
            tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".partial", dir=dest.parent))
            fd = os.open(tmp, _DIR_FLAGS | _NOFOLLOW)
            leftovers.hold(fd)
            if leftovers.still_named(parent, tmp.name, fd):
                break
            os.close(fd)  # a sweeper removed it before it was locked: make another
    finally:
        os.close(parent)
    _HELD[str(tmp)] = fd
    os.chmod(tmp, 0o777 & ~_current_umask())
    return tmp


def release(staging: str | os.PathLike) -> None:
    """Stop holding a folder of :func:`staging_dir`, once renamed into place or removed."""
    fd = _HELD.pop(str(staging), None)
    if fd is not None:
        os.close(fd)


_RENAME_NOREPLACE = 1  # linux/fs.h
_AT_FDCWD = -100  # fcntl.h


def _renameat2():
    """libc's renameat2, or None (not Linux, a libc without it)."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return None


def rename_new(src: str | os.PathLike, dest: str | os.PathLike) -> None:
    """Rename ``src`` (a staging folder or file) to ``dest``, which must not exist:
    FileExistsError when it does, also when it appeared after the caller's own check, where
    rename(2) would silently replace an empty folder or a file. Python's os has no
    no-replace rename, so Linux's renameat2(RENAME_NOREPLACE) is called through libc; where it
    is missing or the file system refuses the flag, a check just before os.rename."""
    src, dest = os.fspath(src), os.fspath(dest)
    call = _renameat2()
    if call is not None:
        import ctypes

        if call(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dest), _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.EINVAL, errno.ENOSYS):  # OSError picks the subclass (FileExistsError...)
            raise OSError(err, os.strerror(err), src, None, dest)
    if os.path.lexists(dest):
        raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), dest)
    os.rename(src, dest)


def is_staging_of(dest: str | os.PathLike, entry: str | os.PathLike) -> bool:
    """Whether ``entry`` is a real folder (not a link) named as :func:`staging_dir` names one
    for ``dest``: ``.<dest name>.<8 random characters>.partial``, beside it."""
    dest, entry = Path(dest), Path(entry)
    name = entry.name
    prefix, suffix = f".{dest.name}.", ".partial"
    if entry.parent != dest.parent or not (name.startswith(prefix) and name.endswith(suffix)):
        return False
    middle = name[len(prefix):-len(suffix)]
    if len(middle) != 8 or not all(c.isalnum() or c == "_" for c in middle):
        return False
    return stat.S_ISDIR(os.lstat(entry).st_mode) if os.path.lexists(entry) else False


def remove_tree(path: str | os.PathLike, within: str | os.PathLike) -> bool:
    """Remove ``path``, a folder a command made under its folder ``within``, never through a
    link: every folder from ``within`` down to ``path`` must be a real folder (checked through
    descriptors, each opened without following a link). True when it is gone, False when it
    was not there, a link or other file stood on the way (then nothing is removed) or some of
    it could not be removed."""
    path, within = Path(path), Path(within)
    parts = path.relative_to(within).parts
    if not parts:
        raise ValueError(f"{path}: remove_tree removes a folder inside {within}, not {within} itself")
    try:
        fd = os.open(within, _DIR_FLAGS)
    except OSError:
        return False
    try:
        for part in parts[:-1]:
            try:
                inner = os.open(part, _DIR_FLAGS | _NOFOLLOW, dir_fd=fd)
            except OSError:
                return False
            os.close(fd)
            fd = inner
        try:
            if not stat.S_ISDIR(os.stat(parts[-1], dir_fd=fd, follow_symlinks=False).st_mode):
                return False
        except FileNotFoundError:
            return False
        if sys.version_info >= (3, 11):
            shutil.rmtree(parts[-1], dir_fd=fd, ignore_errors=True)  # its walk never follows a link
        else:
            shutil.rmtree(_PROC_FD / str(fd) / parts[-1] if _PROC_FD.is_dir() else path, ignore_errors=True)
        try:
            os.stat(parts[-1], dir_fd=fd, follow_symlinks=False)
        except FileNotFoundError:
            return True
        return False
    finally:
        os.close(fd)
