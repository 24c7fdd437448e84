"""The sweep summary callback tabulates each job's result.json."""

import json

from pipeline.sweep import collect


def test_collect_tabulates_jobs(tmp_path):
    for i, k1 in enumerate([16, 32]):
        d = tmp_path / str(i)
        d.mkdir()
        (d / "result.json").write_text(json.dumps({
            "overrides": [f"memory.codebook.k1={k1}"], "seconds": 1.5 + i,
            "scores": {"lagmemo/average": 0.5 + i / 10, "vlmaps/average": 0.4}}))
    (tmp_path / "junk").mkdir()  # a job that wrote nothing is ignored
    df = collect(tmp_path)
    assert list(df["overrides"]) == ["memory.codebook.k1=16", "memory.codebook.k1=32"]
    assert df["lagmemo/average"].tolist() == [0.5, 0.6]
