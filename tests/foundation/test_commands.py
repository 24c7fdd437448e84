"""Commands that explain themselves: `make help` lists every Makefile target, `python -m pipeline --help` and
`python -m pipeline list` list what the pipeline offers, every side entry point answers --help in one screen,
profile=fast is every group's fast option, and a run says where its report and plots are."""

import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from pipeline import catalog

REPO = Path(__file__).resolve().parents[2]
#: a screen
MAX_LINES = 40

#: the side entry points (python -m ...); sensor_card and train_tinyvlm are argparse CLIs
ENTRY_POINTS = ["pipeline.eval.evaluate", "pipeline.eval.evaluate_nav", "pipeline.eval.tune", "pipeline.eval.tune_nav",
                "pipeline.eval.diagnose", "pipeline.eval.ablate", "pipeline.eval.repro", "pipeline.nav.calibrate",
                "pipeline.nav.onsite_study", "pipeline.perception.sensor_card", "pipeline.perception.train_tinyvlm",
                "pipeline.perception.ladder",
                "pipeline.splat.warmup", "pipeline.numerics_probe", "benchmarks.run"]


def _run(*args, timeout=120):
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout)


def makefile_targets() -> set[str]:
    text = (REPO / "Makefile").read_text()
    phony = set(re.search(r"^\.PHONY:(.*)$", text, re.M).group(1).split())
    rules = set(re.findall(r"^([a-zA-Z][a-zA-Z0-9_-]*):(?!=)", text, re.M))
    return phony | rules


@pytest.mark.skipif(shutil.which("make") is None, reason="no make")
def test_make_help_lists_every_target_on_one_line():
    targets = makefile_targets()
    assert {"localize", "calibrate", "calibrate-verify", "view-shot", "warmup", "help"} <= targets
    out = subprocess.run(["make", "-s", "help"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    described = {}
    for line in out.stdout.splitlines():
        m = re.match(r"^  (\S+)\s+(\S.*)$", line)
        if m:
            described.setdefault(m.group(1), []).append(m.group(2))
    missing = sorted(targets - set(described))
    assert not missing, f"make help does not describe: {missing}"
    assert all(len(v) == 1 for v in described.values())


@pytest.mark.parametrize("module", ENTRY_POINTS)
def test_entry_point_answers_help_in_one_screen(module):
    r = _run("-m", module, "--help")
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    assert lines and "usage" in r.stdout.lower()
    assert len(lines) <= MAX_LINES, f"{module} --help: {len(lines)} lines"


def test_pipeline_help_lists_commands_stages_groups_and_scenes():
    r = _run("-m", "pipeline", "--help")
    assert r.returncode == 0, r.stderr[-2000:]
    text = r.stdout
    for word in [*catalog.COMMANDS, *catalog.stage_names(), *catalog.groups(), *catalog.options("scene")]:
        assert re.search(rf"(^|[\s,(]){re.escape(word)}([\s,:)=]|$)", text, re.M), f"--help does not name {word}"
    assert "profile" in text and "fast" in text


def test_pipeline_list_prints_scenes_stages_methods_and_profiles():
    r = _run("-m", "pipeline", "list")
    assert r.returncode == 0, r.stderr
    text = r.stdout
    assert text == catalog.listing()
    for word in [*catalog.options("scene"), *catalog.stage_names(), "lagmemo", "vlmaps", "frontier", "oracle_goal",
                 *catalog.options("profile")]:
        assert word in text
    assert "memory: default," in text                          # the default option first
    bad = _run("-m", "pipeline", "list", "extra")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_stage_list_is_the_runners():
    from pipeline.runner import STAGE_NAMES

    assert catalog.stage_names() == STAGE_NAMES
    assert all(catalog.stages()[n] for n in STAGE_NAMES)


def test_profile_fast_is_every_groups_fast_option():
    from omegaconf import OmegaConf

    from pipeline.runner import compose

    groups = sorted(g for g, opts in catalog.groups().items() if "fast" in opts and g not in ("scene", "profile"))
    assert {"explore", "perception", "recon", "memory", "baseline", "nav"} <= set(groups)
    a = OmegaConf.to_container(compose(["profile=fast"]), resolve=True)
    b = OmegaConf.to_container(compose([f"{g}=fast" for g in groups]), resolve=True)
    assert a == b
    assert a != OmegaConf.to_container(compose([]), resolve=True)
    c = OmegaConf.to_container(compose(["profile=fast", "memory=default"]), resolve=True)   # a later group wins
    assert c["memory"] == OmegaConf.to_container(compose([]), resolve=True)["memory"]


def test_a_run_says_where_its_report_and_plots_are(tmp_path):
    from pipeline.cli import output_lines

    (tmp_path / "report.md").write_text("# r")
    (tmp_path / "a.png").write_bytes(b"")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.png").write_bytes(b"")
    lines = output_lines(SimpleNamespace(path=tmp_path))
    assert lines[0] == f"report: {tmp_path / 'report.md'}"
    assert lines[1].startswith(f"plots:  {tmp_path} (2: ") and "sub/b.png" in lines[1]
    (tmp_path / "other").mkdir()
    assert output_lines(SimpleNamespace(path=tmp_path / "other")) == [f"artifacts: {tmp_path / 'other'}"]
    assert output_lines(None) == []


def test_profile_fast_counts_as_choosing_the_memory_sizing():
    """memory.codebook.k1 needs sizing=fixed, which memory=fast (and so profile=fast) sets."""
    from pipeline.errors import UserError
    from pipeline.overrides import check_overrides

    check_overrides(["profile=fast", "memory.codebook.k1=32"])
    with pytest.raises(UserError):
        check_overrides(["memory.codebook.k1=32"])
    with pytest.raises(UserError, match="profile=fsat"):
        check_overrides(["profile=fsat"])
