"""Files: atomic writes, the checksummed npz format, and one process per output folder."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import math
import os
import re
import secrets
import stat
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..config import available_memory, format_bytes
from ..tuning import MEMORY_CHECK_FROM

FORMAT = "shearband-ensemble-1"


#: The lock file of an output folder (see ``output_lock``).
LOCK_NAME = ".lock"


_HELD_LOCKS: dict[str, tuple[int, int]] = {}  # folder -> (thread id, depth) held here


_HELD_GUARD = threading.Lock()


class WriteError(OSError):
    """A file could not be written. ``str()`` is ``cannot write FILE: REASON`` and names the
    file the caller asked for, never the temporary file of an atomic write; ``errno`` is the
    system's."""

    def __str__(self) -> str:
        return f"cannot write {self.filename}: {self.strerror}"


def check_path(value, what: str) -> Path:
    """``value`` as a ``Path``; an empty or blank string (which ``Path`` would read as the
    current folder) or one with a NUL byte is a ValueError naming ``what``."""
    if isinstance(value, str):
        if not value.strip():
            raise ValueError(
                f"{what}: an empty path ({value!r}) is not allowed (it would mean the current "
                f"folder); give a file or folder name"
            )
        if "\0" in value:
            raise ValueError(f"{what} {value!r}: a path cannot contain a NUL byte")
    return Path(value)


_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a named pipe (FIFO)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def not_regular(path, what: str, mode: int) -> ValueError:
    kind = next((name for test, name in _KINDS if test(mode)), "a special file")
    return ValueError(
        f"{path} is {kind}, not a regular file; a shearband {what} is a regular file, and "
        f"anything else is never read (it could block or never end): remove or rename it"
    )


def open_regular(path: str | os.PathLike, what: str):
    """``path`` opened for binary reading if it is a regular file (or a symbolic link to one).
    Anything else (a FIFO, a device, a socket, a folder) is a ValueError before a byte is
    read: opening a FIFO blocks until a writer comes, a device may never end. The file is
    opened non-blocking and checked again on its descriptor, so it cannot be swapped for a
    FIFO in between. A missing file is a ``FileNotFoundError``."""
    path = check_path(path, what)
    st = os.stat(path)
    if not stat.S_ISREG(st.st_mode):
        raise not_regular(path, what, st.st_mode)
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise not_regular(path, what, st.st_mode)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_text_file(path: str | os.PathLike, what: str, limit: int = 1 << 20) -> str:
    """A small UTF-8 text file (``config.json``), read only if it is a regular file of at
    most ``limit`` bytes (else a ValueError)."""
    with open_regular(path, what) as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        raise ValueError(f"{path}: larger than {format_bytes(limit)}; not a shearband {what}")
    return data.decode()


def probe_writable(folder: str | os.PathLike) -> None:
    """Create and remove a file in ``folder``; an ``OSError`` if no file can be created there.
    A probe, not ``os.access``: root passes ``os.access`` even on a read-only file system."""
    probe = Path(folder) / f".write-probe.{secrets.token_hex(8)}{_TMP_SUFFIX}"
    os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    os.unlink(probe)


def check_output_dir(directory: str | os.PathLike, what: str = "--out") -> Path:
    """Create ``directory`` (and its parents) or say clearly why it cannot be an output folder.

    A ``ValueError`` names the folder when it is an existing file, lies under a file, or
    cannot be created or written (permissions, read-only file system, ...).
    """
    d = check_path(directory, what)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{what} {d} is an existing file, not a folder; choose another {what}")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ValueError(f"{what} {d}: a part of the path is a file, not a folder") from None
    except OSError as e:
        raise ValueError(f"{what} {d} cannot be created: {e.strerror or e}") from None
    try:
        probe_writable(d)
    except OSError as e:
        raise ValueError(
            f"{what} {d} is not writable by this user ({e.strerror or e}); choose another {what}"
        ) from None
    return d


@contextlib.contextmanager
def output_lock(directory: str | os.PathLike, command: str = "shearband"):
    """Hold the exclusive lock of the output folder ``directory`` for the ``with`` block.

    The folder is created if needed (``check_output_dir``); the lock is ``fcntl.flock`` on
    ``DIR/.lock``, which records the holder's pid and ``command``. Another process (or another
    thread of this one) gets a ``ValueError`` naming the folder and the holder's pid at once,
    never a wait. The same thread may nest locks of one folder. The kernel drops the lock when
    the holder dies, however it dies, so a crashed run never leaves the folder locked.

    Once the lock is held no writer of this folder can be alive, so the temporary files that a
    killed writer left (``atomic_savez``'s ``.*.tmp``) are removed, in the folder and in its
    sub-folders that are not output folders of their own (no ``.lock`` file).
    """
    d = check_output_dir(directory)
    key = str(d.resolve())
    me = threading.get_ident()
    with _HELD_GUARD:
        held = _HELD_LOCKS.get(key)
        if held is not None and held[0] == me:
            _HELD_LOCKS[key] = (me, held[1] + 1)
            nested = True
        elif held is not None:
            raise ValueError(
                f"{d} is in use by another thread of this process (pid {os.getpid()}); "
                f"one run per output folder"
            )
        else:
            nested = False
    if nested:
        try:
            yield d
        finally:
            with _HELD_GUARD:
                t, depth = _HELD_LOCKS[key]
                _HELD_LOCKS[key] = (t, depth - 1)
        return
    path = d / LOCK_NAME
    try:  # never through a link (the lock file is truncated), never blocking on a FIFO
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise ValueError(
                f"{path} is a symbolic link, not the lock file of an output folder; remove it "
                f"(it is never followed: the lock file is truncated)"
            ) from None
        raise ValueError(f"{d}: cannot create the lock file {path.name}: {e.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise not_regular(path, "lock file", mode)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 4096, 0).decode(errors="replace").split("\n")[0].strip()
            pid, _, cmd = holder.partition(" ")
            raise ValueError(
                f"{d} is in use by another shearband process (pid {pid or 'unknown'}"
                + (f": {cmd}" if cmd else "")
                + "); wait for it to finish or choose another output folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {command}\n".encode(), 0)
        with _HELD_GUARD:
            _HELD_LOCKS[key] = (me, 1)
        try:
            remove_stale_tmp(d)
            yield d
        finally:
            with _HELD_GUARD:
                _HELD_LOCKS.pop(key, None)
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # closing drops the flock


def remove_stale_tmp(directory: str | os.PathLike[str]) -> list[Path]:
    """Delete ``atomic_savez``'s temporary files under ``directory`` (call it only while
    holding the folder's ``output_lock``); sub-folders with a ``.lock`` of their own are
    output folders of their own and are left to their holder. Returns the files removed."""
    removed = []
    top = os.fspath(directory)
    for root, dirs, files in os.walk(top):
        if Path(root) != Path(top) and LOCK_NAME in files:
            dirs[:] = []
            continue
        for f in files:
            if _TMP_RE.match(f):
                p = Path(root) / f
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
                    removed.append(p)
    return removed


_TMP_SUFFIX = ".tmp"


_TMP_RE = re.compile(r"^\..+\.[0-9a-f]{16}\.tmp$")


def _atomic_write(path, write) -> Path:
    """Write a file atomically: ``write(f)`` fills a temporary file in the same folder, which
    is flushed, ``fsync``ed and renamed over ``path``; then the folder is ``fsync``ed so the
    rename itself survives a power cut. A reader sees the old file or the new one, never a
    partial one, whenever the writer dies. Needs room for both copies while it writes.

    The temporary file is created with mode ``0o666`` and the process's umask applied by the
    kernel (as ``open`` does), so the umask is never changed, not even for a moment.
    """
    with atomic_path(path, keep_suffix=False) as tmp, open(tmp, "xb") as f:  # 0o666 - umask
        write(f)
    return Path(path)


def fsync_dir(directory: Path) -> None:
    try:
        dfd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:  # pragma: no cover - a platform without directory fds
        return
    try:
        os.fsync(dfd)
    except OSError as e:  # pragma: no cover - some file systems cannot sync a folder
        if e.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(dfd)


def atomic_write_text(path, text: str) -> Path:
    """``_atomic_write`` of a UTF-8 text file (``config.json`` and other small records)."""
    data = text.encode()
    return _atomic_write(path, lambda f: f.write(data))


def atomic_write_bytes(path, data: bytes) -> Path:
    """``_atomic_write`` of ``data`` (model weights and their sidecar)."""
    return _atomic_write(path, lambda f: f.write(data))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, keep_suffix: bool = True):
    """A temporary path beside ``path`` for a library that writes a file by name (matplotlib,
    SB3): the same guarantees as ``_atomic_write``. It ends with ``path``'s suffix, which such
    libraries read (``.NAME.<16 hex>.tmp.SUFFIX``; ``keep_suffix=False``: ``.NAME.<16 hex>.tmp``,
    what ``remove_stale_tmp`` recognises); when the block ends without an exception
    the file is ``fsync``ed, renamed over ``path`` and the folder ``fsync``ed, otherwise it is
    removed. An ``OSError`` is a ``WriteError`` naming ``path``, never the temporary file."""
    path = Path(path)
    suffix = path.suffix if keep_suffix else ""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}{_TMP_SUFFIX}{suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise WriteError(e.errno, e.strerror or str(e), str(path)) from e
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):  # best effort: missing, or a read-only folder
            os.unlink(tmp)
        if isinstance(e, OSError) and not isinstance(e, WriteError):
            raise WriteError(e.errno, e.strerror or str(e), str(path)) from e
        raise
    fsync_dir(path.parent)


def atomic_write_bytes_from(path, src) -> Path:
    """``_atomic_write`` of the bytes of the open binary file ``src`` (copied in blocks)."""
    import shutil

    return _atomic_write(path, lambda f: shutil.copyfileobj(src, f, 1 << 20))


def _digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over every array's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.reshape(-1).view(np.uint8).data)
    return h.hexdigest()


def atomic_savez(path, arrays: dict[str, np.ndarray], meta: dict[str, Any], compress=True):
    """Write ``arrays`` and JSON ``meta`` to ``path`` atomically (see ``_atomic_write``).

    ``meta`` gets ``sha256``, a digest of the arrays, which ``read_npz`` checks: an array
    edited after writing (valid zip CRCs or not) is refused."""
    arrays = dict(arrays)
    meta = {**meta, "sha256": _digest(arrays)}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    save: Callable[..., None] = np.savez_compressed if compress else np.savez
    return _atomic_write(path, lambda f: save(f, **arrays))


def _unreadable(path: Path, what: str, e: BaseException) -> ValueError:
    reason = str(e) or type(e).__name__
    if "pickle" in reason:  # numpy's hint is to load it with allow_pickle: never do that
        reason = "it holds pickled Python objects, which shearband never writes nor loads"
    return ValueError(
        f"{path} is not a readable shearband {what} (corrupt or truncated, or not written by "
        f"shearband): {reason}"
    )


_ZIP_HEADS = (b"PK\x03\x04", b"PK\x05\x06")  # a zip's first member, or an empty zip


def _check_zip_head(f, path: Path, what: str) -> None:
    """A file that does not even begin like a zip is called what it is (numpy would read it as
    a pickle and say so)."""
    head = f.read(16)
    f.seek(0)
    if head[:4] in _ZIP_HEADS:
        return
    if not head:
        seen = "it is empty: 0 bytes"
    elif head.startswith(b"\x93NUMPY"):
        seen = "it is a single .npy array"
    else:
        seen = f"it begins with {head[:12]!r}"
    raise ValueError(
        f"{path} is not a readable shearband {what}: it is not a zip/npz file ({seen}); a "
        f"shearband {what} is an .npz file (a zip archive) written by shearband"
    )


def _check_members(z, path: Path, what: str) -> None:
    """Nothing is sized from the file's own claims: every member's array header must describe
    no more bytes than the member holds, and all members together must fit the memory."""
    infos = z.zip.infolist()
    total = sum(i.file_size for i in infos)
    if total > MEMORY_CHECK_FROM:
        avail = available_memory()
        if avail is not None and total > avail:
            raise ValueError(
                f"its members would take {format_bytes(total)} when read, more than the "
                f"{format_bytes(avail)} of memory available"
            )
    fmt = np.lib.format
    for info in infos:
        with z.zip.open(info) as m:
            version = fmt.read_magic(m)
            if version == (1, 0):
                shape, _, dtype = fmt.read_array_header_1_0(m)
            else:
                shape, _, dtype = fmt.read_array_header_2_0(m)
            if dtype.hasobject:
                raise ValueError(
                    "it holds pickled Python objects, which shearband never writes nor loads"
                )
            need = math.prod(shape) * dtype.itemsize
            if need > info.file_size:
                raise ValueError(
                    f"member {info.filename!r} claims an array of shape {shape} "
                    f"({format_bytes(need)}) but holds {format_bytes(info.file_size)}"
                )


def _load(path, fmt: str, what: str, arrays: bool):
    """``(meta, arrays or None)`` of a file written by ``atomic_savez``, read from one open of
    a regular file (``open_regular``). ``meta`` must be a JSON table of format ``fmt``."""
    path = check_path(path, what)
    with open_regular(path, what) as f:
        _check_zip_head(f, path, what)
        try:
            with np.load(f, allow_pickle=False) as z:
                _check_members(z, path, what)
                if "meta" not in z.files:
                    raise ValueError("it has no 'meta' member")
                raw = z["meta"]
                if raw.dtype != np.uint8 or raw.ndim != 1:
                    raise ValueError("its 'meta' member is not JSON text")
                meta = json.loads(bytes(raw).decode())
                if isinstance(meta, dict) and meta.get("format") == fmt and arrays:
                    out = {k: z[k] for k in z.files}  # reads every member: CRC-checked
                else:
                    out = None
        except Exception as e:  # zipfile.BadZipFile, bad CRC, JSON errors, EOF, MemoryError..
            raise _unreadable(path, what, e) from e
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not a shearband {what} (its meta is not a table)")
    if meta.get("format") != fmt:
        raise ValueError(
            f"{path}: not a shearband {what} (format {meta.get('format')!r}, expected {fmt!r})"
        )
    return meta, out


def read_meta(path: Path, fmt: str, what: str) -> dict[str, Any]:
    """The JSON ``meta`` member alone (CRC-checked), which must be a table of format ``fmt``."""
    return _load(path, fmt, what, arrays=False)[0]


def read_npz(path, fmt: str, what: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a file written by ``atomic_savez``; a truncated or corrupt file is a ValueError
    (zip CRCs are checked on every member), never silently used. Only a regular file is read
    (``open_regular``), a file that is no zip is called so, no array is sized from the file's
    claims beyond what it holds, and pickled objects are never loaded. What the arrays hold is
    checked by the loader of each format."""
    path = check_path(path, what)
    meta, arrays = _load(path, fmt, what, arrays=True)
    arrays.pop("meta")
    digest = meta.pop("sha256", None)  # files written before digests were kept have none
    if digest is not None and digest != _digest(arrays):
        raise ValueError(
            f"{path}: its arrays do not match the digest recorded when this {what} was written "
            f"(edited or damaged after writing); refusing it"
        )
    return arrays, meta
