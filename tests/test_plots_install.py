"""The physicist's install, ``pip install -e '.[plots]'``: no Gymnasium, no torch, no
Stable-Baselines3. ``shearband rollout``, ``plot`` and a ``reproduce`` target must run to the
end and draw their figures with those packages made unimportable (a meta-path blocker in a
child process, so this interpreter's imports do not count)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

BLOCKED = ("gymnasium", "torch", "stable_baselines3")

SCRIPT = textwrap.dedent(
    """
    import importlib.abc, sys
    BLOCKED = {blocked!r}

    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ImportError(f"{{name}} is blocked: the [plots] install does not have it")
            return None

    sys.meta_path.insert(0, Blocker())
    from shearband.cli import main
    out = sys.argv[1]
    rc = main(["rollout", "--lx", "8", "--ly", "8", "--samples", "2", "--steps", "64",
               "--out", out + "/run"])
    assert rc == 0, rc
    rc = main(["plot", out + "/run", "--out", out + "/figs"])
    assert rc == 0, rc
    rc = main(["reproduce", "fig6", "--preset", "tiny", "--out", out + "/repro"])
    assert rc == 0, rc
    leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
    assert not leaked, leaked
    print("OK")
    """
)


def test_rollout_plot_and_reproduce_run_without_gymnasium_torch_or_sb3(tmp_path):
    script = SCRIPT.format(blocked=BLOCKED)
    p = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert p.returncode == 0 and p.stdout.strip().endswith("OK"), p.stderr[-3000:]
    assert list((tmp_path / "run").glob("*.png")), "rollout drew no figure"
    assert list((tmp_path / "figs").glob("*.png")), "plot drew no figure"
    assert list((tmp_path / "repro").glob("*.png")), "reproduce drew no figure"
