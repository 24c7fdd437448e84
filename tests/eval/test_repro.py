"""``make check-repro``'s fingerprints and comparison, on toy artifacts."""

import json

import pandas as pd

from pipeline.eval.repro import artifact_hashes, compare, main
from pipeline.runner import run_target
from tests.foundation.toy_pipeline import REGISTRY, make_cfg


def _record(arts):
    from pipeline.eval.repro import stage_record

    return {"stages": {n: stage_record(a) for n, a in arts.items()}}


def test_same_run_matches_and_a_changed_file_is_named(tmp_path):
    a = _record(run_target(make_cfg(str(tmp_path / "one")), registry=REGISTRY, report=lambda s: None))
    b = _record(run_target(make_cfg(str(tmp_path / "two")), registry=REGISTRY, report=lambda s: None))
    lines, ok = compare(a, b)
    assert ok and all("MATCH" in ln and "key same" in ln for ln in lines)
    c = _record(run_target(make_cfg(str(tmp_path / "three"), **{"c.offset": 1.0}), registry=REGISTRY,
                           report=lambda s: None))
    lines, ok = compare(a, c)
    assert not ok
    assert [ln.split()[0] for ln in lines if "DIFFERS" in ln] == ["c"]
    assert "result.parquet" in next(ln for ln in lines if ln.startswith("c "))


def test_parquet_timing_columns_do_not_count(tmp_path):
    for d, secs in (("x", 1.0), ("y", 2.5)):
        (tmp_path / d).mkdir()
        pd.DataFrame({"goal": [1, 2], "lookup_ms": [secs, secs], "x": [0.5, 0.25]}).to_parquet(tmp_path / d / "t.parquet")
    assert artifact_hashes(tmp_path / "x") == artifact_hashes(tmp_path / "y")
    pd.DataFrame({"goal": [1, 2], "lookup_ms": [1.0, 1.0], "x": [0.5, 0.3]}).to_parquet(tmp_path / "y" / "t.parquet")
    assert artifact_hashes(tmp_path / "x") != artifact_hashes(tmp_path / "y")


def test_missing_reference_is_one_line(tmp_path, capsys):
    assert main(["scene=tiny", f"ref={tmp_path / 'none.json'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "write=true" in err[0]


def test_committed_references_are_complete():
    from pipeline.eval.repro import RESULTS
    from pipeline.runner import load_registry, upstream_order

    refs = sorted(RESULTS.glob("repro_*.json"))
    assert refs
    closure = set(upstream_order(load_registry(), "score"))   # what check-repro runs
    assert {"explore", "memory", "vlmaps", "localize", "score"} <= closure
    for f in refs:
        ref = json.loads(f.read_text())
        assert set(ref["stages"]) == closure and ref["numerics"]["torch"]
        assert all(len(r["key"]) == 16 and r["files"] for r in ref["stages"].values())


def test_a_reference_of_another_isa_class_is_named(tmp_path):
    """Another CPU vendor / x86-64 level: every key differs by construction, and the comparison says why
    instead of a bare 'key differs'."""
    from pipeline.eval.repro import isa_note

    a = _record(run_target(make_cfg(str(tmp_path / "one")), registry=REGISTRY, report=lambda s: None))
    ref = {**a, "numerics": {"isa_class": "GenuineIntel/x86-64-v4"},
           "stages": {n: {**r, "key": "0" * 16} for n, r in a["stages"].items()}}
    now = {**a, "numerics": {"isa_class": "AuthenticAMD/x86-64-v3"}}
    assert isa_note(ref, now) == "other ISA class (reference: GenuineIntel/x86-64-v4, here: AuthenticAMD/x86-64-v3)"
    lines, ok = compare(ref, now)
    assert ok and all("MATCH" in ln and "key differs: other ISA class" in ln for ln in lines)
    assert isa_note(now, now) is None and isa_note({"stages": {}}, now) is None   # same class / not recorded
    lines, _ = compare({**ref, "numerics": {}}, now)
    assert all("key differs)" in ln for ln in lines)
