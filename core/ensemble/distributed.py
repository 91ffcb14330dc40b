"""The Dask runner: batches as tasks on a Dask cluster (``client``), and opening one."""

from __future__ import annotations

import contextlib
import logging
import re
import socket
import struct
import threading
import time

from ..config import available_memory, format_bytes
from .batching import default_batch_size, merge, progress_bar
from .plan import check_count


def run_distributed(plan, client, task, threads, batch_size, progress):
    """The observables of ``plan`` (its ``empty_data`` layout), its batches run as tasks on
    ``client``'s workers: ``task(plan, lo, hi, threads)`` returns ``(lo, hi, data)`` of the
    samples ``lo:hi`` (``core.ensemble.runner.run_batch_task``). ``batch_size`` None: about
    two batches per worker."""
    from dask.distributed import as_completed

    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    bs = batch_size or max(1, min(default_batch_size(plan, 1), -(-plan.samples // (2 * n_workers))))
    futures = [
        client.submit(task, plan, lo, min(plan.samples, lo + bs), threads, pure=False)
        for lo in range(0, plan.samples, bs)
    ]
    data = plan.empty_data()
    with progress_bar(plan.steps * plan.samples, progress, "ensemble") as bar:
        for fut in as_completed(futures):
            lo, hi, part = fut.result()
            merge(data, part, lo)
            if bar is not None:
                bar.update(plan.steps * (hi - lo))
    return data


_log = logging.getLogger(__name__)

MAX_WORKERS = 1024  # the most Dask worker processes `open_client` starts

#: The memory an idle LocalCluster worker process holds (interpreter, numpy, numba, dask:
#: about 150 MiB measured; 256 MiB leaves room for its first task).
WORKER_BYTES = 256 << 20

#: The longest ``timeout`` (seconds) ``open_client`` takes (``--timeout``).
MAX_TIMEOUT = 3600.0

#: Dask addresses a sweep may connect to: a scheme, a host and a port.
_ADDRESS = re.compile(r"^(tcp|tls|ws|wss|ucx)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(\d{1,5})$")


def check_scheduler_address(address: str) -> str:
    """``address`` if it is a Dask scheduler address ``SCHEME://HOST:PORT``, else a ValueError."""
    m = _ADDRESS.match(address) if isinstance(address, str) else None
    if m is None or not 1 <= int(m.group(3)) <= 65535:
        raise ValueError(
            f"--scheduler must be a Dask scheduler address like tcp://HOST:8786 (scheme tcp, "
            f"tls, ws, wss or ucx, a host and a port in [1, 65535]), got {address!r}"
        )
    return address


def check_timeout(timeout) -> float:
    """``timeout`` (seconds) if it is a finite number in ``(0, MAX_TIMEOUT]``, else a
    ValueError."""
    if (
        isinstance(timeout, bool)
        or not isinstance(timeout, int | float)
        or not 0 < timeout <= MAX_TIMEOUT  # also rejects NaN
    ):
        raise ValueError(
            f"timeout must be a number of seconds in (0, {MAX_TIMEOUT:g}], got {timeout!r}"
        )
    return float(timeout)


# --- the probe: is the peer a Dask scheduler? ------------------------------------------------
#: The largest first message a scheduler may send: its handshake is about 60 bytes.
_HANDSHAKE_MAX = 1 << 16


class _NoAnswer(Exception):
    """The peer gave no answer before the deadline (``str``: what happened)."""


def _show(data: bytes) -> str:
    """The first line of what a peer sent, for a message: text as text, else bytes."""
    line = data.split(b"\n", 1)[0].rstrip(b"\r")[:60]
    if line and all(32 <= c < 127 for c in line):
        return repr(line.decode())
    return repr(data[:16])


def _recv(sock: socket.socket, n: int, deadline: float, got: bytes = b"") -> bytes:
    """Exactly ``n`` bytes (fewer if the peer closes), or ``_NoAnswer`` at the deadline."""
    buf = bytearray(got)
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _NoAnswer("it accepted the connection but sent nothing" if not buf else
                            f"it sent {len(buf)} bytes and then nothing")  # fmt: skip
        sock.settimeout(left)
        try:
            chunk = sock.recv(min(n - len(buf), 1 << 16))
        except TimeoutError:
            continue
        if not chunk:
            break
        buf += chunk
    return bytes(buf)


def _client_handshake() -> bytes:
    """What a Dask client sends first (as ``distributed.comm.core.connect`` does): a server
    that speaks another protocol answers it at once (``HTTP/1.1 400 Bad Request``)."""
    import pickle
    import sys

    import msgpack

    info = {"compression": None, "python": list(sys.version_info[:3]),
            "pickle-protocol": pickle.HIGHEST_PROTOCOL}  # fmt: skip
    msg = msgpack.packb(info)
    body = struct.pack("<QQ", 1, len(msg)) + msg
    return struct.pack("<Q", len(body)) + body


def _judge_handshake(sock: socket.socket, address: str, deadline: float) -> None:
    """Read the handshake a Dask scheduler sends first on every connection (Dask's TCP
    framing: an 8-byte length, then that many bytes: a count of frames, their lengths and the
    msgpack frames) and judge it, reading at most ``_HANDSHAKE_MAX`` bytes, so that no
    length the peer sends is ever allocated."""
    not_dask = f"{address} is not a Dask scheduler"
    head = _recv(sock, 8, deadline)
    if not head:
        raise ValueError(
            f"{not_dask}: it closed the connection without a word (a Dask scheduler greets "
            f"every connection with its handshake); check the address and the port"
        )

    def more() -> bytes:  # what else came at once, to show it
        sock.settimeout(0.2)
        with contextlib.suppress(OSError):
            return head + sock.recv(256)
        return head

    if len(head) < 8:
        raise ValueError(f"{not_dask}: it sent {_show(head)} and closed the connection")
    (n,) = struct.unpack("<Q", head)
    if not 16 <= n <= _HANDSHAKE_MAX:
        seen = more()
        what = (f"it answered {_show(seen)}" if seen[:1].isalpha() or seen[:1] == b"<" else
                f"its first 8 bytes announce a length of {n} bytes, where Dask's handshake "
                f"is about 60")  # fmt: skip
        raise ValueError(
            f"{not_dask}: {what}; check the address and the port (a scheduler listens on "
            f"8786 by default, its dashboard on 8787)"
        )
    body = _recv(sock, n, deadline)
    ok = len(body) == n
    if ok:
        (nf,) = struct.unpack_from("<Q", body)
        ok = 1 <= nf <= 64 and 8 + 8 * nf <= n
    if ok:
        lengths = struct.unpack_from(f"<{nf}Q", body, 8)
        ok = 8 + 8 * nf + sum(lengths) == n
    if ok:
        try:
            import msgpack
        except ImportError:  # pragma: no cover - msgpack comes with distributed
            return
        first = body[8 + 8 * nf : 8 + 8 * nf + lengths[0]]
        try:
            msg = msgpack.unpackb(first, raw=False, strict_map_key=False)
        except Exception:
            msg = None
        ok = isinstance(msg, dict) and bool({"compression", "python", "pickle-protocol"} & set(msg))
    if not ok:
        raise ValueError(
            f"{not_dask}: what it sent first ({_show(head + body)}) is not Dask's handshake; "
            f"check the address and the port"
        )


def _probe_blocking(scheme, host, port, address, timeout, deadline, ssl_context, hostname):
    last = "no attempt finished"
    delay = 0.01
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _NoAnswer(f"last attempt: {last}")
        try:
            sock = socket.create_connection((host, port), timeout=left)
            break
        except socket.gaierror as e:
            raise ValueError(
                f"no Dask scheduler answered at {address}: unknown host {host!r} ({e.strerror})"
            ) from None
        except OSError as e:  # refused, unreachable: a scheduler may still be starting
            last = e.strerror or str(e) or type(e).__name__
            time.sleep(max(0.0, min(delay, deadline - time.monotonic())))
            delay = min(1.0, 2 * delay)
    with sock:
        if ssl_context is not None:
            import ssl

            sock.settimeout(max(0.001, deadline - time.monotonic()))
            try:
                sock = ssl_context.wrap_socket(sock, server_hostname=hostname)
            except TimeoutError:
                raise _NoAnswer("the TLS handshake did not finish") from None
            except (ssl.SSLError, OSError) as e:
                raise ValueError(
                    f"{address}: the TLS handshake failed ({e}): not a Dask scheduler with "
                    f"TLS, or its certificates and yours (Security) do not match"
                ) from None
        try:
            sock.settimeout(max(0.001, deadline - time.monotonic()))
            try:
                sock.sendall(_client_handshake())
            except TimeoutError:
                raise _NoAnswer("it accepted the connection but does not read") from None
            _judge_handshake(sock, address, deadline)
        except (BrokenPipeError, ConnectionResetError):
            raise ValueError(
                f"{address} is not a Dask scheduler: it closed the connection without a word "
                f"(a Dask scheduler greets every connection with its handshake); check the "
                f"address and the port"
            ) from None
        except OSError as e:
            raise ValueError(
                f"{address} is not a Dask scheduler: the connection failed "
                f"({e.strerror or e}) before it sent Dask's handshake"
            ) from None


def _probe(address: str, timeout: float, security=None) -> None:
    """Ask the peer at ``address`` for the handshake a Dask scheduler sends first, on a raw
    socket, within ``timeout`` seconds in all (name resolution, connection, TLS, the
    handshake; a refused connection is retried until then, as Dask does). A peer that sends
    nothing is "no Dask scheduler answered"; one that sends something else is "not a Dask
    scheduler", and no length it sends is allocated. ``ws``/``wss``/``ucx`` are not probed
    (``open_client`` bounds them by its deadline)."""
    m = _ADDRESS.match(address)
    if m is None:
        check_scheduler_address(address)  # the ValueError that names the address
        return
    scheme, host, port = m.group(1), m.group(2).strip("[]"), int(m.group(3))
    if scheme not in ("tcp", "tls"):
        return
    ctx = hostname = None
    if scheme == "tls":
        from distributed import Security

        args = (security or Security()).get_connection_args("client")
        ctx, hostname = args.get("ssl_context"), args.get("server_hostname")
        if ctx is None:
            raise ValueError(
                f"--scheduler {address}: tls:// needs TLS certificates: pass security (a "
                f"distributed.Security) or set distributed.comm.tls in Dask's configuration "
                f"(docs/cluster.md)"
            )
    deadline = time.monotonic() + timeout
    box: dict = {}

    def run():
        try:
            _probe_blocking(scheme, host, port, address, timeout, deadline, ctx, hostname)
        except BaseException as e:  # handed to the caller
            box["error"] = e

    th = threading.Thread(target=run, name="shearband-probe", daemon=True)
    th.start()
    th.join(timeout + 0.5)  # name resolution has no timeout of its own: bound it here
    if th.is_alive():
        raise ValueError(
            f"no Dask scheduler answered at {address} within {timeout:g} s (name resolution or "
            f"the connection did not finish)"
        )
    e = box.get("error")
    if isinstance(e, _NoAnswer):
        raise ValueError(f"no Dask scheduler answered at {address} within {timeout:g} s ({e})")
    if e is not None:
        raise e


def _connect(address: str, timeout: float, security):
    """A ``Client`` of the scheduler at ``address``, or a ValueError within ``timeout``
    seconds plus a grace of 5: the probe first, then the Client, in a thread of its own so that
    a scheduler that passes the probe and then stalls cannot hold the caller."""
    from dask.distributed import Client

    t0 = time.monotonic()
    try:
        _probe(address, timeout, security)
    except RuntimeError as refusal:  # distributed's, e.g. "encryption required" on tcp://
        raise _refused(address, refusal) from None
    left = max(1.0, timeout - (time.monotonic() - t0))
    box: dict = {}

    def run():
        try:
            box["client"] = Client(address, timeout=f"{left}s", security=security)
        except BaseException as e:  # handed to the caller
            box["error"] = e

    th = threading.Thread(target=run, name="shearband-connect", daemon=True)
    th.start()
    th.join(left + 5)
    if th.is_alive():
        raise ValueError(
            f"no Dask scheduler answered at {address} within {timeout:g} s (it sent Dask's "
            f"handshake, then stalled)"
        )
    e = box.get("error")
    if isinstance(e, OSError | TimeoutError):
        raise ValueError(
            f"no Dask scheduler answered at {address} within {timeout:g} s ({e})"
        ) from None
    if isinstance(e, RuntimeError):
        raise _refused(address, e) from None
    if e is not None:
        raise e
    return box["client"]


def _refused(address: str, e: RuntimeError) -> ValueError:
    """distributed's RuntimeError refusing a connection (a ``Security`` that requires
    encryption, given a plain ``tcp://`` address) as the ValueError the commands report."""
    hint = (
        "; a Security that requires encryption needs a tls:// scheduler address"
        if "encryption" in str(e) and address.startswith("tcp://")
        else ""
    )
    return ValueError(f"cannot connect to the Dask scheduler at {address}: {e}{hint}")


def check_local_workers(workers: int) -> int:
    """``workers`` LocalCluster processes, if they fit the memory (``WORKER_BYTES`` each)."""
    need = workers * WORKER_BYTES
    avail = available_memory()
    if avail is not None and need > avail:
        raise ValueError(
            f"--workers {workers}: {workers} local worker processes need about "
            f"{format_bytes(need)} of memory ({format_bytes(WORKER_BYTES)} each, before any "
            f"task) but only {format_bytes(avail)} is available; use at most "
            f"{max(1, avail // WORKER_BYTES)}"
        )
    return workers


@contextlib.contextmanager
def open_client(
    cluster: str | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    dashboard: bool = False,
    timeout: float = 30.0,
    security=None,
):
    """A Dask client: ``cluster="local"`` starts a LocalCluster on loopback with ``workers``
    processes (if they fit the memory: ``WORKER_BYTES`` each); ``scheduler`` connects to a
    running one (``tcp://HOST:PORT``, or ``tls://`` with ``security``, a
    ``distributed.Security``, or TLS settings in Dask's configuration); neither yields None
    (in-process).

    A scheduler is probed first on a raw socket (``_probe``): a peer that does not answer
    within ``timeout`` seconds (at most ``MAX_TIMEOUT``) is a ValueError "no Dask scheduler
    answered", one that answers something else (an HTTP or SSH server) a ValueError "not a
    Dask scheduler", and nothing is allocated from its bytes. The whole connection is bounded
    by ``timeout`` plus a few seconds, never a hang.

    A Dask scheduler runs whatever task reaches it: see docs/cluster.md for the trust boundary.
    """
    workers = check_count(workers, "workers", 1, MAX_WORKERS)
    timeout = check_timeout(timeout)
    if cluster is None and scheduler is None:
        yield None
        return
    if scheduler is not None:
        check_scheduler_address(scheduler)
        client = _connect(scheduler, timeout, security)
        with client:
            if dashboard:
                _log.info("dashboard: %s", client.dashboard_link)
            yield client
        return
    if cluster != "local":
        raise ValueError(f"cluster must be 'local' (or pass a scheduler address), got {cluster!r}")
    check_local_workers(workers)
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0" if dashboard else None,
            processes=True,
        ) as lc,
        Client(lc) as client,
    ):
        if dashboard:
            _log.info("dashboard: %s", client.dashboard_link)
        yield client
