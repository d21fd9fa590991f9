"""The benchmark runner's quick mode runs in-process and writes well-formed JSON (no speed asserted)."""

from __future__ import annotations

import json

import pytest

run_mod = pytest.importorskip("benchmarks.run")


def test_quick_run_writes_json(tmp_path) -> None:
    out = tmp_path / "results.json"
    res = run_mod.run(quick=True, out=out, only=["layers", "backward", "accuracy", "descriptor"], verbose=False)
    data = json.loads(out.read_text())
    assert data["quick"] is True and res["quick"] is True
    for key in ("cpu", "cores", "torch", "numba", "kornia", "date"):
        assert key in data["machine"]
    names = {r["row"] for r in data["rows"]}
    assert {
        "floor (1 elementwise pass)",
        "layer (ApparentRelief+CelShading, auto)",
        "forward+backward (grad normal, ARM)",
        "fast vs reference: max err / range(L)",
        "CelShading (fused)",
        "ApparentRelief (fused)",
    } <= names
    for r in data["rows"]:
        assert {"row", "size", "sigma", "ms", "group"} <= set(r)
        if r["row"].startswith("layer"):
            assert r["ms"] > 0 and r["naive_ms"] > 0 and r["speedup_vs_naive"] > 0
    targets = {t["target"]: t for t in data["targets"]}
    assert len(data["targets"]) >= 5
    for t in data["targets"]:
        assert t["op"] in ("<=", ">=") and isinstance(t["pass"], bool)
    # accuracy is a correctness target, so it must hold even in quick mode
    assert targets["fast (exact FIR) vs reference max err / range(L)"]["pass"] is True
    assert any(t.startswith("ApparentRelief / CelShading") for t in targets)


def test_missing_and_failing_rows_are_reported(tmp_path, capsys) -> None:
    missing = run_mod._external("bench_does_not_exist", "bench", lambda fn: fn())
    assert missing({"quick": True})[0]["status"] == "not available"

    def broken(cfg):
        raise RuntimeError("boom in a row")

    run_mod.ROWS["broken_test_row"] = broken
    try:
        res = run_mod.run(quick=True, out=tmp_path / "r.json", only=["broken_test_row"], verbose=False)
    finally:
        del run_mod.ROWS["broken_test_row"]
    assert "boom in a row" in capsys.readouterr().out
    assert "boom in a row" in res["errors"]["broken_test_row"]
    assert res["rows"][0]["status"] == "error"


def test_functional_curvature_bench_quick(tmp_path) -> None:
    import json

    from benchmarks import bench_functional_curvature as B

    out = tmp_path / "fc.json"
    assert B.main(["--quick", "--repeats", "1", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    for key in ("date", "first_call_s", "uncached_ms", "repeated_ms", "operator_ms", "ratio", "vertices"):
        assert key in res, key
    assert res["ratio"] == res["repeated_ms"] / res["operator_ms"]  # no speed assertion: quick numbers mean nothing
