"""Whole-pipeline timings: `make localize` cold (fresh artifact root) and warm (everything cached).

Targets: warm under 5 % of cold and under 30 s; cold demo run under 20 minutes
on 2 cores. The cold run's artifacts stay in ``benchmarks/_work/artifacts`` so the other benchmarks
can reuse them (``LAGMEMO_ARTIFACTS``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from pipeline.studies import bench_results

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
WORK = HERE / "_work" / "artifacts"


def _localize(scene: str, root: Path, extra: list[str]) -> tuple[float, str]:
    env = {**os.environ, "LAGMEMO_ARTIFACTS": str(root)}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "pipeline", "stage=score", f"scene={scene}", "runtime.progress=false",
                        *extra], cwd=REPO, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"localize {scene} failed: {r.stderr[-3000:]}")
    return dt, r.stdout + r.stderr


def stage_times(root: Path, scene: str) -> dict[str, dict]:
    latest = json.loads((root / scene / "latest.json").read_text())["keys"]
    out = {}
    for stage, key in latest.items():
        m = json.loads((root / scene / stage / key / "manifest.json").read_text())
        out[stage] = {"wall_s": m["wall_seconds"], "cpu_s": m["cpu_seconds"], "peak_rss_mb": m["peak_rss_bytes"] / 1e6,
                      "size_mb": m["size_bytes"] / 1e6}
    return out


def main(quick: bool = False, results_dir: Path | None = None) -> str:
    scene = "tiny" if quick else "demo"
    extra = ["recon=fast", "memory=fast"] if quick else []
    root = WORK if not quick else HERE / "_work" / "quick"
    if root.exists():
        import shutil

        shutil.rmtree(root / scene, ignore_errors=True)
    cold, _ = _localize(scene, root, extra)
    warm, log = _localize(scene, root, extra)
    reused = log.count("reused")
    stages = stage_times(root, scene)
    res = {"scene": scene, "cold_s": cold, "warm_s": warm, "ratio": warm / cold, "stages_reused_warm": reused,
           "stages": stages}
    out_dir = bench_results(results_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "pipeline.json").write_text(json.dumps(res, indent=2))
    rows = "\n".join(f"| {s} | {v['wall_s']:.1f} | {v['cpu_s']:.1f} | {v['peak_rss_mb']:.0f} | {v['size_mb']:.2f} |"
                     for s, v in stages.items())
    return (f"## Whole pipeline (`make localize SCENE={scene}`)\n\n"
            f"Cold (fresh artifact root): **{cold:.1f} s** (target < 1200 s). Warm (all cached, {reused} stages "
            f"reused): **{warm:.1f} s** = {100 * warm / cold:.1f} % of cold (targets < 5 %, < 30 s).\n\n"
            f"| stage | wall s | CPU s | peak RSS MB | size MB |\n|---|---|---|---|---|\n{rows}\n")


if __name__ == "__main__":
    print(main(quick="quick" in sys.argv))
