"""The helpers of tests/inproc.py: a bounded in-process ``main`` and the one-child batch."""

from __future__ import annotations

import threading
import time

import pytest
from inproc import bounded, cli_batch, exit_status


def test_exit_status_is_what_the_console_script_would_exit_with():
    assert exit_status(lambda argv: None, []) == 0
    assert exit_status(lambda argv: 3, []) == 3

    def exits(argv):
        raise SystemExit(int(argv[0]))

    assert exit_status(exits, ["2"]) == 2
    with pytest.raises(KeyError):  # a traceback is not an exit status
        exit_status(lambda argv: {}["x"], [])


def test_bounded_gives_a_timeout_for_a_hang_and_passes_errors_on():
    release = threading.Event()
    rc, wall = bounded(lambda argv: release.wait(30), [], timeout=0.2)
    release.set()
    assert rc == "timeout" and 0.2 <= wall < 10
    rc, _ = bounded(lambda argv: time.sleep(0.01) or 5, [], timeout=30)
    assert rc == 5
    with pytest.raises(ZeroDivisionError):
        bounded(lambda argv: 1 / 0, [], timeout=30)


def test_cli_batch_runs_every_case_in_one_child_with_its_own_stderr(tmp_path):
    small = ["--lx", "6", "--steps", "5", "--samples", "1", "--quiet", "--no-plots"]
    cases = {
        "bad-lx": ["rollout", "--lx", "0", "--out", str(tmp_path / "a"), "--quiet"],
        "ok": ["rollout", *small, "--out", str(tmp_path / "b")],
        "bad-cmd": ["no-such-command"],
    }
    got = cli_batch(cases, timeout=120)
    assert list(got) == ["bad-lx", "ok", "bad-cmd"]
    rc, err = got["bad-lx"]
    assert rc == 2 and err.startswith("shearband rollout") and "lx" in err, err
    assert got["ok"] == (0, "") and (tmp_path / "b" / "result.npz").is_file()
    rc, err = got["bad-cmd"]
    assert rc == 2 and "invalid choice" in err and "lx" not in err, err  # its own stderr
