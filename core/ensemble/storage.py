"""Files: atomic writes, the checksummed npz format, and one process per output folder."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import re
import secrets
import threading
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "shearband-ensemble-1"


#: The lock file of an output folder (see ``output_lock``).
LOCK_NAME = ".lock"


_HELD_LOCKS: dict[str, tuple[int, int]] = {}  # folder -> (thread id, depth) held here


_HELD_GUARD = threading.Lock()


def check_output_dir(directory: str | os.PathLike, what: str = "--out") -> Path:
    """Create ``directory`` (and its parents) or say clearly why it cannot be an output folder.

    A ``ValueError`` names the folder when it is an existing file, lies under a file, or
    cannot be created or written (permissions, read-only file system, ...).
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ValueError(f"{what} {d} is an existing file, not a folder; choose another {what}")
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ValueError(f"{what} {d}: a part of the path is a file, not a folder") from None
    except OSError as e:
        raise ValueError(f"{what} {d} cannot be created: {e.strerror or e}") from None
    if not os.access(d, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {d} is not writable by this user; choose another {what}")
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
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError as e:
        raise ValueError(f"{d}: cannot create the lock file {path.name}: {e.strerror}") from None
    try:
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


def remove_stale_tmp(directory: str | os.PathLike) -> list[Path]:
    """Delete ``atomic_savez``'s temporary files under ``directory`` (call it only while
    holding the folder's ``output_lock``); sub-folders with a ``.lock`` of their own are
    output folders of their own and are left to their holder. Returns the files removed."""
    removed = []
    for root, dirs, files in os.walk(directory):
        if Path(root) != Path(directory) and LOCK_NAME in files:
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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}{_TMP_SUFFIX}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)
    return path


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


def _digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 over every array's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.reshape(-1).view(np.uint8))
    return h.hexdigest()


def atomic_savez(path, arrays: dict[str, np.ndarray], meta: dict[str, Any], compress=True):
    """Write ``arrays`` and JSON ``meta`` to ``path`` atomically (see ``_atomic_write``).

    ``meta`` gets ``sha256``, a digest of the arrays, which ``read_npz`` checks: an array
    edited after writing (valid zip CRCs or not) is refused."""
    arrays = dict(arrays)
    meta = {**meta, "sha256": _digest(arrays)}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    save = np.savez_compressed if compress else np.savez
    return _atomic_write(path, lambda f: save(f, **arrays))


def _unreadable(path: Path, what: str, e: BaseException) -> ValueError:
    reason = str(e)
    if "pickle" in reason:  # numpy's hint is to load it with allow_pickle: never do that
        reason = "it holds pickled Python objects, which shearband never writes nor loads"
    return ValueError(
        f"{path} is not a readable shearband {what} (corrupt or truncated, or not written by "
        f"shearband): {reason}"
    )


def _read_meta(path: Path, fmt: str, what: str) -> dict[str, Any]:
    """The JSON ``meta`` member alone (CRC-checked), which must be a table of format ``fmt``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError("it has no 'meta' member")
            raw = z["meta"]
        if raw.dtype != np.uint8 or raw.ndim != 1:
            raise ValueError("its 'meta' member is not JSON text")
        meta = json.loads(bytes(raw).decode())
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as e:  # zipfile.BadZipFile, bad CRC, JSON errors, EOF...
        raise _unreadable(path, what, e) from e
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: not a shearband {what} (its meta is not a table)")
    if meta.get("format") != fmt:
        raise ValueError(
            f"{path}: not a shearband {what} (format {meta.get('format')!r}, expected {fmt!r})"
        )
    return meta


def read_npz(path, fmt: str, what: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a file written by ``atomic_savez``; a truncated or corrupt file is a ValueError
    (zip CRCs are checked on every member), never silently used. Pickled objects are never
    loaded. What the arrays hold is checked by the loader of each format."""
    path = Path(path)
    meta = _read_meta(path, fmt, what)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}  # reads every member: CRC-checked
    except (FileNotFoundError, IsADirectoryError, PermissionError):
        raise
    except Exception as e:
        raise _unreadable(path, what, e) from e
    arrays.pop("meta")
    digest = meta.pop("sha256", None)  # files written before digests were kept have none
    if digest is not None and digest != _digest(arrays):
        raise ValueError(
            f"{path}: its arrays do not match the digest recorded when this {what} was written "
            f"(edited or damaged after writing); refusing it"
        )
    return arrays, meta
