"""The README's result blocks agree with benchmarks/results/, and the check catches a hand edit."""

import json
import shutil
from pathlib import Path

import pytest

from pipeline.eval import readme

ROOT = Path(__file__).resolve().parents[2]
FILES = ("evaluation.json", "evaluation_nav.json", "localize_tiny.txt", readme.NOTES,
         "evaluation_earlier/evaluation.json", "evaluation_earlier_query/evaluation.json")


@pytest.fixture()
def copy(tmp_path):
    """A README and the result files it is generated from, in a temp folder."""
    res = tmp_path / "results"
    res.mkdir()
    for f in FILES:
        (res / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / "benchmarks" / "results" / f, res / f)
    md = tmp_path / "README.md"
    shutil.copy(ROOT / "README.md", md)
    return md, res


def _block(text: str, name: str) -> str:
    return next(m.group("body") for m in readme.BLOCK_RE.finditer(text) if m.group("name") == name)


def test_readme_agrees_with_the_results():
    text = (ROOT / "README.md").read_text()
    assert readme.stale_blocks(text) == []
    assert readme.main(["--check"]) == 0
    names = [m.group("name") for m in readme.BLOCK_RE.finditer(text)]
    assert sorted(names) == sorted(readme.BLOCKS)            # every block is there, once


def test_a_number_edited_by_hand_fails_the_check(copy, capsys):
    md, res = copy
    text = md.read_text()
    loc = _block(text, "localisation")
    lagmemo = next(ln for ln in loc.splitlines() if ln.startswith("| LagMemo |"))
    value = lagmemo.split("|")[2].split()[0]                 # LagMemo's object success, e.g. "58.5"
    edited = lagmemo.replace(value, f"{float(value) + 1:.1f}", 1)
    md.write_text(text.replace(lagmemo, edited))
    assert readme.main(["--check", "--readme", str(md), "--results", str(res)]) == 1
    assert "results:localisation" in capsys.readouterr().err
    assert readme.main(["--write", "--readme", str(md), "--results", str(res)]) == 0
    assert md.read_text() == text                             # --write restores the JSON's number


def test_a_changed_result_file_fails_the_check_until_written(copy):
    md, res = copy
    d = json.loads((res / "evaluation_nav.json").read_text())
    row = next(p for p in d["pooled"] if p["method"] == "lagmemo" and p["modality"] == "average")
    row["success"]["value"] = 0.333
    (res / "evaluation_nav.json").write_text(json.dumps(d))
    assert readme.stale_blocks(md.read_text(), res) == ["navigation"]
    assert readme.main(["--write", "--readme", str(md), "--results", str(res)]) == 0
    assert "| LagMemo | 33.3 [" in _block(md.read_text(), "navigation")
    assert readme.stale_blocks(md.read_text(), res) == []


def test_the_earlier_configuration_note_follows_the_commit(copy):
    md, res = copy
    d = json.loads((res / "evaluation.json").read_text())
    commit = readme._commit_and_date(d["machine"])[0]
    notes = {"evaluation.json": {"commit": commit, "note": "Made with an earlier configuration (test)."}}
    (res / readme.NOTES).write_text(json.dumps(notes))
    assert notes["evaluation.json"]["note"] in readme.localisation(res)
    d["machine"] = d["machine"].replace(commit, "fffffff")                                # a rerun at another commit
    (res / "evaluation.json").write_text(json.dumps(d))
    out = readme.localisation(res)
    assert notes["evaluation.json"]["note"] not in out and "commit fffffff" in out


def test_ground_truth_rows_are_labelled(copy):
    md, res = copy
    loc = readme.localisation(res)
    room = next(ln for ln in loc.splitlines() if ln.startswith("| room prior"))
    assert "[reads ground truth" in room
    nav = readme.navigation(res)
    oracle = next(ln for ln in nav.splitlines() if ln.startswith("| oracle"))
    assert "[reads ground truth" in oracle
    assert "oracle" not in nav.split("- Paired gaps:")[1].split("\n")[0]     # a ceiling is not paired against


def test_navigation_ceilings_are_named_and_a_full_ablation_is_paired(copy):
    """Each ceiling gets its own line with its SR from the JSON; an ablation run on every house is paired."""
    md, res = copy
    d = json.loads((res / "evaluation_nav.json").read_text())
    gt = d.get("reads_ground_truth") or []
    assert len(gt) == 2
    nav = readme.navigation(res)
    ceil = next(ln for ln in nav.splitlines() if ln.startswith("- Ceilings"))
    for m in gt:
        sr = next(p for p in d["pooled"] if p["method"] == m and p["modality"] == "average")["success"]["value"]
        assert f"{readme.NAV_LABELS[m]} {100 * sr:.1f} %" in ceil
    assert len(d["houses"]["lagmemo_noverify"]) == d["n_houses"]                # the default: every house
    assert "LagMemo, no verification:" in nav.split("- Paired gaps:")[1].split("\n")[0]
    assert "ran on the first houses only" not in nav


def test_today_s_navigation_json_shows_the_primary_rule(copy):
    md, res = copy
    d = json.loads((res / "evaluation_nav.json").read_text())
    for p in d["pooled"]:
        p["success_lenient"] = dict(p["success"])            # what score_nav writes today: three rules
    d["reads_ground_truth"] = ["oracle"]
    (res / "evaluation_nav.json").write_text(json.dumps(d))
    header = next(ln for ln in readme.navigation(res).splitlines() if ln.startswith("| method |"))
    assert header.split(" | ")[1:5] == ["SR", "SR (0.25 m)", "SR (lenient)", "SPL"]


def test_bad_input_is_one_line(copy, capsys):
    md, res = copy
    md.write_text("# no blocks\n")
    assert readme.main(["--check", "--readme", str(md), "--results", str(res)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: README has no block for") and "\n" not in err
    (res / "evaluation.json").unlink()
    md.write_text((ROOT / "README.md").read_text())
    assert readme.main(["--check", "--readme", str(md), "--results", str(res)]) == 2
    assert "evaluation.json: missing" in capsys.readouterr().err


def _run(commit, gaps, lag, vl):
    """A minimal evaluation.json: per-modality gaps and the two methods' average success."""
    return {"pair": ["lagmemo", "vlmaps"], "houses": list(range(1000, 1026)),
            "machine": f"x86_64, commit {commit}, 2026-12-22 04:00 UTC",
            "gap": [{"modality": m, "value": v} for m, v in zip(readme.MODALITIES, gaps)],
            "pooled": [{"method": "lagmemo", "modality": "average", "value": lag},
                       {"method": "vlmaps", "modality": "average", "value": vl}]}


def test_the_change_block_splits_the_gap_into_goals_and_query(tmp_path):
    """Earlier gap +9.4, the same protocol on today's goals +5.0, today's +8.0 (average): goals and sensor
    -4.4 points, the query +3.0; per modality the same differences."""
    runs = {"evaluation_earlier": _run("aaa", [0.035, 0.161, 0.088, 0.094], 0.453, 0.359),
            "evaluation_earlier_query": _run("bbb", [0.02, 0.10, 0.03, 0.05], 0.40, 0.35),
            "": _run("ccc", [0.02, 0.15, 0.07, 0.08], 0.40, 0.32)}
    for sub, d in runs.items():
        (tmp_path / sub).mkdir(exist_ok=True)
        (tmp_path / sub / "evaluation.json").write_text(json.dumps(d))
    text = readme.localisation_change(tmp_path)
    assert "| aaa | +3.5 | +16.1 | +8.8 | +9.4 | 45.3 / 35.9 |" in text
    assert "| ccc | +2.0 | +15.0 | +7.0 | +8.0 | 40.0 / 32.0 |" in text
    assert "(+9.4 to +8.0), today's goals and sensor account for -4.4 points and VLMaps' per-modality query for +3.0" in text
    assert "object -1.5 / +0.0, text -6.1 / +5.0, image -5.8 / +4.0" in text
    # VLMaps found less with today's query (32.0 against 35.0 %): said, with the smaller gap as the conservative one
    assert "(32.0 against 35.0 % on average)" in text and "the smaller gap, +5.0 points" in text
    runs["evaluation_earlier_query"]["pooled"][1]["value"] = 0.30
    (tmp_path / "evaluation_earlier_query" / "evaluation.json").write_text(json.dumps(runs["evaluation_earlier_query"]))
    assert "did not carry over" not in readme.localisation_change(tmp_path)
    (tmp_path / "evaluation_earlier_query" / "evaluation.json").unlink()
    with pytest.raises(readme.ReadmeError, match="evaluation_earlier_query"):
        readme.localisation_change(tmp_path)
