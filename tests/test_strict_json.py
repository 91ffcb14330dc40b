"""One strict-JSON sanitiser (``core.strict_json``) for every record the project writes:
numpy's NaN and infinities become ``null`` like Python's, so ``metrics.json`` stays valid
JSON (it once let a numpy NaN through as the token ``NaN``)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from core.strict_json import dumps_strict, json_safe


def _strict_loads(text: str):
    def refuse(token):
        raise ValueError(f"not strict JSON: {token}")

    return json.loads(text, parse_constant=refuse)


def test_every_non_finite_float_becomes_null_and_numpy_becomes_python():
    obj = {
        "py_nan": math.nan,
        "np_nan": np.float64("nan"),
        "np32_inf": np.float32("-inf"),
        "arr": np.array([1.0, np.nan, np.inf]),
        "ints": (np.int64(3), np.uint8(4)),
        "flag": np.bool_(True),
        7: "int key",
    }
    out = _strict_loads(dumps_strict(json_safe(obj)))
    assert out == {
        "py_nan": None,
        "np_nan": None,
        "np32_inf": None,
        "arr": [1.0, None, None],
        "ints": [3, 4],
        "flag": True,
        "7": "int key",
    }
    with pytest.raises(ValueError, match="not strict JSON"):
        dumps_strict({"x": np.float64("nan")})  # json_safe was skipped: refused, not written


def test_metrics_json_stays_strict_with_a_numpy_nan(tmp_path, monkeypatch):
    from shearband.reproduce import report, targets

    t = next(t for t in targets.TARGETS if t.name == "fig6")

    def draw(ctx, res):
        paths, metrics = t.draw(ctx, res)
        return paths, metrics | {"numpy_nan": np.float64("nan"), "numpy_inf": np.float32("inf")}

    patched = tuple(dataclasses.replace(x, draw=draw) if x is t else x for x in targets.TARGETS)
    monkeypatch.setattr(targets, "TARGETS", patched)
    monkeypatch.setattr(report, "TARGETS", patched, raising=False)
    report.reproduce(["fig6"], "tiny", tmp_path, progress=False, log=lambda s: None)
    text = (tmp_path / "metrics.json").read_text()
    m = _strict_loads(text)  # the token NaN would be refused here
    found = [v for v in m["targets"].values() if "numpy_nan" in v.get("metrics", {})]
    assert found and found[0]["metrics"]["numpy_nan"] is None
    assert found[0]["metrics"]["numpy_inf"] is None
