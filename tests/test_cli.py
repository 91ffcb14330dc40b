"""The ``shearband`` command line: rollout writes a result with provenance and figures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import core
from shearband.cli import main


def test_rollout_writes_result_config_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "rollout",
                "--lattice",
                "tilted",
                "--lx",
                "16",
                "--steps",
                "300",
                "--samples",
                "3",
                "--seed",
                "5",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    r = core.load_result(out)
    assert r.config == core.ModelConfig(lattice="tilted", lx=16, ly=16)
    assert r.seed == 5 and r.steps == 300 and r.samples == 3
    assert r.meta["version"] == core.__version__
    assert r.meta["command"].startswith("shearband rollout")
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"] == 5 and cfg["config"]["lattice"] == "tilted"
    for name in ("avrho", "band_density", "hamming", "density_map"):
        png = out / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the same seed through the library gives the same numbers
    again = core.run_ensemble(r.config, 300, 3, seed=5, times=r.times)
    np.testing.assert_array_equal(again.raw("avrho"), r.raw("avrho"))
    # plot redraws from the saved result alone
    (out / "avrho.png").unlink()
    assert main(["plot", str(out)]) == 0
    assert (out / "avrho.png").exists()


def test_rollout_refuses_to_overwrite_and_reports_bad_input(tmp_path):
    out = tmp_path / "run"
    main(
        [
            "rollout",
            "--lx",
            "8",
            "--steps",
            "10",
            "--samples",
            "2",
            "--out",
            str(out),
            "--quiet",
            "--no-plots",
        ]
    )
    with pytest.raises(SystemExit, match="exists"):
        main(["rollout", "--lx", "8", "--steps", "10", "--out", str(out), "--quiet"])
    with pytest.raises(SystemExit, match="ly must be even"):
        main(
            [
                "rollout",
                "--lattice",
                "tilted",
                "--lx",
                "8",
                "--ly",
                "7",
                "--out",
                str(tmp_path / "x"),
                "--quiet",
            ]
        )
    with pytest.raises(SystemExit, match="refresh"):
        main(["rollout", "--refresh", "0.9", "0.1", "--out", str(tmp_path / "y"), "--quiet"])
    with pytest.raises(SystemExit, match="not a readable"):
        (tmp_path / "z").mkdir()
        (tmp_path / "z" / "result.npz").write_bytes(b"garbage")
        main(["plot", str(tmp_path / "z")])


def test_console_script_is_installed_and_runs_a_rollout(tmp_path, capsys):
    # the `shearband` entry point that pip installed next to this interpreter, not the module
    exe = Path(sys.executable).with_name("shearband")
    assert exe.is_file(), f"no console script at {exe}: pip install -e ."

    def run(*args):
        return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=300)

    p = run("--help")
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("usage: shearband ") and "rollout" in p.stdout
    assert "[--version]" in p.stdout
    with pytest.raises(SystemExit) as e:  # the same parser, in this process
        main(["--version"])
    assert e.value.code == 0 and core.__version__ in capsys.readouterr().out
    out = tmp_path / "run"
    obs = ("avrho", "hamming")
    p = run("rollout", "--lx", "6", "--steps", "20", "--samples", "2", "--seed", "3",
            "--observables", *obs, "--out", str(out), "--quiet", "--no-plots")  # fmt: skip
    assert p.returncode == 0, p.stderr
    r = core.load_result(out)
    assert r.config == core.ModelConfig(lx=6, ly=6) and (r.steps, r.samples) == (20, 2)
    again = core.run_ensemble(r.config, 20, 2, seed=3, observables=obs, times=r.times)
    assert set(r.data) == set(again.data)
    for k in r.data:
        np.testing.assert_array_equal(r.raw(k), again.raw(k), err_msg=k)
    p = run("rollout", "--lx", "0", "--out", str(tmp_path / "bad"))  # a bad input: status 2
    assert p.returncode == 2 and p.stderr.startswith("shearband rollout") and "lx" in p.stderr
    assert "Traceback" not in p.stderr
