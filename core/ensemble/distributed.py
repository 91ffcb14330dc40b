"""The Dask runner: batches as tasks on a Dask cluster (``client``), and opening one."""

from __future__ import annotations

import contextlib
import logging
import math
import re

from .plan import _check_count
from .runner import _default_batch_size, _merge, _progress, _run_batch_task


def _run_distributed(plan, client, threads, batch_size, progress):
    from dask.distributed import as_completed

    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    bs = batch_size or max(
        1, min(_default_batch_size(plan, 1), -(-plan.samples // (2 * n_workers)))
    )
    futures = [
        client.submit(_run_batch_task, plan, lo, min(plan.samples, lo + bs), threads, pure=False)
        for lo in range(0, plan.samples, bs)
    ]
    data = plan.empty_data()
    with _progress(plan.steps * plan.samples, progress, "ensemble") as bar:
        for fut in as_completed(futures):
            lo, hi, part = fut.result()
            _merge(data, part, lo)
            if bar is not None:
                bar.update(plan.steps * (hi - lo))
    return data


#: Dask addresses a sweep may connect to: a scheme, a host and a port.
_log = logging.getLogger(__name__)

MAX_WORKERS = 1024  # the most Dask worker processes `open_client` starts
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
    processes; ``scheduler`` connects to a running one (``tcp://HOST:PORT``, or ``tls://`` with
    ``security``, a ``distributed.Security``, or TLS settings in Dask's configuration), giving
    up with a ValueError after ``timeout`` seconds; neither yields None (in-process).

    A Dask scheduler runs whatever task reaches it: see docs/cluster.md for the trust boundary.
    """
    workers = _check_count(workers, "workers", 1, MAX_WORKERS)
    if (
        isinstance(timeout, bool)
        or not isinstance(timeout, int | float)
        or not 0 < timeout < math.inf
    ):
        raise ValueError(f"timeout must be a finite number of seconds > 0, got {timeout!r}")
    if cluster is None and scheduler is None:
        yield None
        return
    if scheduler is not None:
        check_scheduler_address(scheduler)
        from dask.distributed import Client

        try:
            client = Client(scheduler, timeout=f"{timeout}s", security=security)
        except (OSError, TimeoutError) as e:
            raise ValueError(
                f"no Dask scheduler answered at {scheduler} within {timeout:g} s ({e})"
            ) from None
        with client:
            if dashboard:
                _log.info("dashboard: %s", client.dashboard_link)
            yield client
        return
    if cluster != "local":
        raise ValueError(f"cluster must be 'local' (or pass a scheduler address), got {cluster!r}")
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
