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


def test_sweep_dirs_are_per_process(tmp_path):
    """Two sweeps started in the same second get two sweep dirs (time with microseconds and the pid)."""
    import subprocess
    import sys
    from pathlib import Path

    from omegaconf import OmegaConf

    repo = Path(__file__).resolve().parents[2]
    conf = OmegaConf.load(repo / "conf" / "config.yaml")
    assert OmegaConf.to_container(conf.hydra.sweep)["dir"] == "${lagmemo_hydra_dir:${paths.artifacts},sweeps}"
    code = f"from pipeline.config import hydra_dir; print(hydra_dir({str(tmp_path)!r}, 'sweeps'))"
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, cwd=repo)
             for _ in range(2)]
    dirs = [p.communicate(timeout=120)[0].strip() for p in procs]
    assert dirs[0] != dirs[1]
    assert all(Path(d).parent.parent == tmp_path / "_hydra" / "sweeps" for d in dirs)
