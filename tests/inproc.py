"""Command lines run in the test's own interpreter, with a bound on their wall time.

A child interpreter costs its start-up and imports (1-3 s of CPU for ``agents``); a test that
only needs a command's exit status and messages calls its ``main(argv)`` here instead. Where
the failure mode under test is a hang, ``main`` runs in a daemon thread and the test waits at
most ``timeout`` seconds: a hang is then a failed test, not a dead test run (the stuck thread
is left behind). Tests that need a real process (a kill, a lock held by another process, an
address-space cap, blocked imports) keep their subprocess.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence


def exit_status(main: Callable[[list[str]], object], argv: Sequence[str]) -> int:
    """``main(argv)``'s exit status, as the console script would exit: its return value (None
    is 0) or the code of the ``SystemExit`` it raised. Any other exception propagates."""
    try:
        rc = main(list(argv))
    except SystemExit as e:
        rc = e.code
    return 0 if rc is None else rc


def bounded(
    main: Callable[[list[str]], object], argv: Sequence[str], timeout: float
) -> tuple[int | str, float]:
    """``(exit status, wall seconds)`` of ``main(argv)`` run in a daemon thread, or
    ``("timeout", timeout)`` if it has not ended after ``timeout`` seconds. An exception other
    than ``SystemExit`` is raised again here, so that a traceback fails the test."""
    box: dict = {}

    def run() -> None:
        try:
            box["rc"] = exit_status(main, argv)
        except BaseException as e:  # noqa: BLE001  (handed to the caller below)
            box["error"] = e

    t0 = time.monotonic()
    th = threading.Thread(target=run, name="inproc-main", daemon=True)
    th.start()
    th.join(timeout)
    wall = time.monotonic() - t0
    if th.is_alive():
        return "timeout", wall
    if "error" in box:
        raise box["error"]
    return box["rc"], wall


# The child of ``cli_batch``: each case's ``shearband.cli.main(argv)`` with ``sys.stderr`` (and
# the log records) sent to a buffer of its own, then one line ``@inproc@ [key, status, stderr]``
# (JSON).
# A traceback is printed into the buffer and is status 1; ``SystemExit("text")`` prints the
# text and is status 1, as the interpreter does.
_BATCH_CHILD = r"""
import io, json, logging, resource, sys, traceback
mem = int(sys.argv[1])
if mem:
    resource.setrlimit(resource.RLIMIT_AS, (mem, mem))

class _Stderr(logging.StreamHandler):
    stream = property(lambda self: sys.stderr, lambda self, value: None)

logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", handlers=[_Stderr()])
from shearband.cli import main
for key, argv in json.loads(sys.stdin.read()):
    buf, real = io.StringIO(), sys.stderr
    sys.stderr = buf
    try:
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
        if rc is None:
            rc = 0
        elif not isinstance(rc, int):
            print(rc, file=buf)
            rc = 1
    except BaseException:
        traceback.print_exc(file=buf)
        rc = 1
    finally:
        sys.stderr = real
    print("@inproc@", json.dumps([key, rc, buf.getvalue()]), flush=True)
"""


def cli_batch(
    cases: dict[str, Sequence[str]], timeout: float = 300, mem: int = 8 << 30
) -> dict[str, tuple[int | str, str]]:
    """``{key: (exit status, stderr)}`` of ``shearband ARGV`` for every case, run one after the
    other in ONE child interpreter (its address space capped at ``mem`` bytes): the cases
    whose failure mode is a crash of the interpreter (a segmentation fault, an OOM kill) or a
    hang keep a process of their own, and share its start-up. A case the child did not finish
    (it died, or ``timeout`` seconds passed) gets the child's fate as its status: ``"timeout"``
    or the negative signal number, with the child's last stderr."""
    import json
    import subprocess
    import sys

    todo = [[k, list(v)] for k, v in cases.items()]
    try:
        p = subprocess.run(
            [sys.executable, "-c", _BATCH_CHILD, str(mem)],
            input=json.dumps(todo),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        out, fate, tail = p.stdout, p.returncode, p.stderr[-3000:]
    except subprocess.TimeoutExpired as e:
        out = e.stdout.decode() if isinstance(e.stdout, bytes) else (e.stdout or "")
        fate, tail = "timeout", ""
    done = {}
    for line in out.splitlines():
        if line.startswith("@inproc@ "):
            key, rc, err = json.loads(line.removeprefix("@inproc@ "))
            done[key] = (rc, err)
    return {k: done.get(k, (fate, tail)) for k in cases}
