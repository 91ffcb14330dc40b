"""``shearband bench`` runs end to end on a tiny preset and reports every mode."""

from __future__ import annotations

import functools
import json

import numpy as np

from shearband import bench
from shearband.cli import main


def test_bench_smoke_preset_writes_table_json_and_pareto(tmp_path, capsys, monkeypatch):
    # The timings of a real bench spend 0.5 s of CPU per mode and size; the report's shape
    # needs only some positive timing of each.
    monkeypatch.setattr(bench, "speed", functools.partial(bench.speed, budget_s=0.004))
    assert main(["bench", "--preset", "smoke", "--out", str(tmp_path), "--quiet"]) == 0
    report = json.loads((tmp_path / "bench.json").read_text())
    assert [r["mode"] for r in report["modes"]] == [m.name for m in bench.MODES]
    for r in report["modes"]:
        assert all(v > 0 for v in r["ns_per_site"].values())
        assert set(r["ensemble"]) == {"avrho", "band_density", "hamming"}
    ref = report["modes"][0]
    assert ref["first_difference_t_over_L"]["median"] is None  # the reference never differs
    assert (tmp_path / "pareto.png").read_bytes()[:4] == b"\x89PNG"
    assert "float32/exact" in (tmp_path / "modes.md").read_text()
    assert report["command"].startswith("shearband bench")


def test_same_stream_comparison_finds_a_planted_difference():
    first, equal = bench.same_stream(bench.Mode("float64"), "site", 8, 30, seed=1)
    assert first is None and equal.all()
    first, equal = bench.same_stream(
        bench.Mode("float64", "window", window=1, exact_every=10**6), "site", 16, 200, seed=1
    )
    assert first is not None and not equal[first] and np.all(equal[:first])
