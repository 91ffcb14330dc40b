"""``core.kernels.drop_stale_caches``: numba caches a kernel by its own file, so a kernel that
calls an njit function of another file keeps the old callee after that file changes, unless
the cache is dropped. The env's and the look-ahead's kernels call ``core.kernels``' helpers."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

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


def _run(tmp_path, value: int, drop: bool) -> int:
    (tmp_path / "callee.py").write_text(CALLEE.format(value=value))
    (tmp_path / "caller.py").write_text(CALLER.format(drop=drop))
    env = os.environ | {
        "NUMBA_CACHE_DIR": str(tmp_path / "cache"),
        "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path]),
    }
    out = subprocess.run(
        [sys.executable, "-c", "import caller; print(caller.g())"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1])


@pytest.mark.parametrize("drop", [False, True])
def test_a_changed_callee_is_recompiled_only_with_the_drop(tmp_path, drop):
    assert _run(tmp_path, 1, drop) == 1
    # a new callee: numba alone serves the caller's stale machine code from its cache
    assert _run(tmp_path, 2, drop) == (2 if drop else 1)
