"""``core.kernels.drop_stale_caches``: numba caches a kernel by its own file, so a kernel that
calls an njit function of another file keeps the old callee after that file changes, unless
the cache is dropped. The env's and the look-ahead's kernels call ``core.kernels``' helpers."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

CALLEE = "from numba import njit\n\n@njit(cache=True)\ndef f():\n    return {value}\n"
CALLER = textwrap.dedent(
    """
    from numba import njit
    import core.kernels as K
    import callee

    @njit(cache=True)
    def g():
        return callee.f()

    if {drop}:
        K.drop_stale_caches((g,), (callee.__file__,), "caller")
    """
)


# One child interpreter runs every case: for each, the caller is imported with the callee's
# first body, then its modules are forgotten, the callee's file is rewritten and the caller is
# imported again, as a new process would import it, from the same on-disk cache. Each case
# has a folder of its own (its own cache entries). Bytecode is not written: the two callees
# differ in one digit, and a .pyc stamped with the same second and size would be reused.
CHILD = textwrap.dedent(
    """
    import importlib, sys
    sys.dont_write_bytecode = True
    for d, drop in zip(sys.argv[1::2], sys.argv[2::2]):
        sys.path.insert(0, d)
        got = []
        for value in (1, 2):
            with open(d + "/callee.py", "w") as f:
                f.write({callee!r}.format(value=value))
            for name in ("caller", "callee"):
                sys.modules.pop(name, None)
            importlib.invalidate_caches()
            got.append(importlib.import_module("caller").g())
        sys.path.remove(d)
        print(drop, *got)
    """
).format(callee=CALLEE)


def _run_all(tmp_path, drops) -> dict[bool, list[int]]:
    """``{drop: [g() with callee 1, g() with callee 2 after the edit]}`` from one child."""
    argv = []
    for drop in drops:
        d = tmp_path / f"drop_{drop}"
        d.mkdir()
        (d / "caller.py").write_text(CALLER.format(drop=drop))
        argv += [str(d), str(drop)]
    env = os.environ | {
        "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
        "PYTHONPATH": os.pathsep.join(sys.path),
    }
    out = subprocess.run(
        [sys.executable, "-c", CHILD, *argv],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines()]
    return {row[0] == "True": [int(v) for v in row[1:]] for row in rows}


def test_a_changed_callee_is_recompiled_only_with_the_drop(tmp_path):
    got = _run_all(tmp_path, (False, True))
    # a new callee: numba alone serves the caller's stale machine code from its cache
    assert got == {False: [1, 1], True: [1, 2]}
