"""Where studies and benchmarks write (pipeline/studies.py): under the artifact root by default, into the
tracked benchmarks/results only with publish=true (or out=benchmarks/results); every study command line
takes both options, and no other module builds a path into benchmarks/results."""

import ast
import importlib
from pathlib import Path

import pytest

from pipeline.errors import UserError
from pipeline.studies import BENCH_DIR, RESULTS_DIR, STUDIES, bench_out, bench_results, flag, study_out

REPO = Path(__file__).resolve().parents[2]

#: every study command line and its option tuple
STUDY_CLIS = ["pipeline.eval.evaluate", "pipeline.eval.evaluate_nav", "pipeline.eval.tune", "pipeline.eval.tune_nav",
              "pipeline.eval.diagnose", "pipeline.eval.ablate", "pipeline.nav.calibrate", "pipeline.nav.onsite_study",
              "pipeline.perception.ladder"]


def test_default_output_is_under_the_artifact_root(tmp_path):
    d = study_out({}, tmp_path / "arts")
    assert d.path == tmp_path / "arts" / STUDIES and not d.publish
    assert not d.path.is_relative_to(RESULTS_DIR)
    rel = study_out({}, "some/root")                       # relative roots are taken from the repository root
    assert rel.path == (REPO / "some" / "root" / STUDIES).resolve() and not rel.publish


def test_publishing_is_explicit(tmp_path):
    assert study_out({"publish": "true"}, tmp_path) == type(study_out({}, tmp_path))(RESULTS_DIR, True)
    assert study_out({"out": "benchmarks/results"}, tmp_path).publish
    assert study_out({"out": str(RESULTS_DIR)}, tmp_path).publish
    other = study_out({"out": str(tmp_path / "x")}, tmp_path)
    assert other.path == tmp_path / "x" and not other.publish
    assert not study_out({"publish": "false"}, tmp_path).publish


@pytest.mark.parametrize("opts", [{"publish": "true", "out": "/tmp/elsewhere"}, {"publish": "maybe"}, {"out": ""}])
def test_bad_output_options_are_one_line_errors(opts, tmp_path):
    with pytest.raises(UserError) as e:
        study_out(opts, tmp_path)
    assert "\n" not in str(e.value)


def test_flag_values():
    assert flag("TRUE", "x") and flag("1", "x") and flag(True, "x")
    assert not flag("no", "x") and not flag("false", "x")
    with pytest.raises(UserError):
        flag("tru", "x")


def test_bench_output_mirrors_benchmarks_and_publishes_only_when_asked(tmp_path, monkeypatch):
    d = bench_out({}, tmp_path)
    assert d.path == tmp_path / STUDIES / "bench" and not d.publish
    assert bench_out({"publish": "true"}, tmp_path).path == BENCH_DIR
    assert bench_out({"out": "benchmarks"}, tmp_path).publish
    assert bench_out({"out": str(tmp_path / "b")}, tmp_path) == type(d)(tmp_path / "b", False)
    monkeypatch.setenv("LAGMEMO_ARTIFACTS", str(tmp_path / "env"))     # a bench module run on its own
    assert bench_results() == tmp_path / "env" / STUDIES / "bench" / "results"
    assert bench_results(tmp_path / "r") == tmp_path / "r"


@pytest.mark.parametrize("name", STUDY_CLIS)
def test_every_study_takes_out_and_publish(name):
    mod = importlib.import_module(name)
    assert {"out", "publish"} <= set(mod.CLI_OPTS)


def _results_paths(path: Path) -> list[int]:
    """Lines of ``path`` whose code (not text) names benchmarks/results: the literal, or ``<the benchmarks
    folder> / "results"`` (a left side that names "benchmarks", ``__file__`` or ``HERE``)."""
    lines = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Constant) and node.value in ("benchmarks/results", "benchmarks/results/"):
            lines.append(node.lineno)
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div) and isinstance(node.right, ast.Constant) \
                and node.right.value == "results":
            left = ast.unparse(node.left)
            if "'benchmarks'" in left or '"benchmarks"' in left or "__file__" in left or left == "HERE":
                lines.append(node.lineno)
    return lines


def test_only_the_output_helpers_name_the_reference_folder():
    allowed = {"pipeline/studies.py", "pipeline/eval/results.py", "pipeline/eval/repro.py"}   # repro reads its refs
    files = [*(REPO / "pipeline").rglob("*.py"), *(REPO / "benchmarks").glob("*.py")]
    bad = {str(f.relative_to(REPO)): ls for f in files
           if str(f.relative_to(REPO)) not in allowed and (ls := _results_paths(f))}
    assert not bad, f"paths into benchmarks/results outside pipeline/studies.py: {bad}"


def test_the_checker_finds_such_a_path(tmp_path):
    f = tmp_path / "m.py"
    f.write_text('from pathlib import Path\nOUT = Path("x") / "benchmarks" / "results"\nB = "benchmarks/results"\n'
                 'C = Path(__file__).parent / "results"\nD = dest.path / "results"\n')
    assert _results_paths(f) == [2, 3, 4]
