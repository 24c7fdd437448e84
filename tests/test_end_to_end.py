"""Tiny end-to-end run: `scene=tiny` with every group's fast profile through `score`, in a temporary root.

Budget: under 3 minutes on 2 cores (override the ceiling with LAGMEMO_E2E_LIMIT_S on a loaded machine).
"""

import os
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.runner import compose, run_target

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = float(os.environ.get("LAGMEMO_E2E_LIMIT_S", "180"))


def fast_overrides() -> list[str]:
    return ["scene=tiny", "profile=fast"]          # every group's fast option (conf/profile/fast.yaml)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("artifacts")
    cfg = compose(fast_overrides() + [f"paths.artifacts={root}", "runtime.progress=false"])
    t0 = time.perf_counter()
    arts = run_target(cfg, "score", report=lambda s: None)
    return arts, time.perf_counter() - t0, root


def test_runs_every_stage_within_budget(run):
    arts, elapsed, root = run
    assert set(arts) == {"explore", "goals", "perceive", "reconstruct", "memory", "vlmaps", "localize", "score"}
    assert all(Path(a.path).is_relative_to(root) for a in arts.values())
    assert elapsed < LIMIT_S, f"tiny end-to-end took {elapsed:.0f}s (budget {LIMIT_S:.0f}s)"


def test_report_structure(run):
    arts, _, _ = run
    sc = arts["score"]
    scores = sc.table("scores")
    assert list(scores.columns)[:5] == ["method", "modality", "n", "success", "mean_best_distance_m"]
    methods = set(scores["method"])
    assert "vlmaps" in methods and any(m.startswith("lagmemo") for m in methods)
    for m in methods:
        sub = scores[scores["method"] == m].set_index("modality")
        assert set(sub.index) == {"object", "text", "image", "average"}
        assert sub.loc["average", "n"] == sub.loc[["object", "text", "image"], "n"].sum() > 0
        assert sub["success"].dropna().between(0, 1).all()
    md = sc.file("report.md").read_text()
    for heading in ("# Goal localisation", "## Top-5 success rate (%)", "## Mean distance", "## Failure breakdown"):
        assert heading in md
    assert md.count("| lagmemo") >= 2 and "| vlmaps |" in md
    for png in ("topdown_predictions.png", "success_bars.png"):
        assert sc.file(png).read_bytes()[:4] == b"\x89PNG"


def test_predictions_land_in_the_house(run):
    arts, _, _ = run
    pred = arts["localize"].table("predictions")
    assert len(pred) > 0 and pred["rank"].between(1, 5).all()
    xyz = pred[["x", "y", "z"]].to_numpy()
    assert np.isfinite(xyz).all()
    m = arts["explore"].zarr("map")
    cell = float(m.attrs["cell_m"])
    ox, oz = m.attrs["origin_xz"]
    house = np.asarray(m["navigable"][:], bool) | np.asarray(m["occupied"][:], bool)
    iz, ix = np.nonzero(house)
    x0, x1 = ox + ix.min() * cell - 0.5, ox + ix.max() * cell + 0.5
    z0, z1 = oz + iz.min() * cell - 0.5, oz + iz.max() * cell + 0.5
    assert ((xyz[:, 0] >= x0) & (xyz[:, 0] <= x1) & (xyz[:, 2] >= z0) & (xyz[:, 2] <= z1)).all()


def _reseal(root: Path) -> None:
    """Re-hash every file of an artifact directory into its manifest (after a deliberate edit)."""
    import json

    from pipeline.store import MANIFEST, file_hash

    m = json.loads((root / MANIFEST).read_text())
    m["files"] = {rel: {"size": (root / rel).stat().st_size, "xxh3": file_hash(root / rel)} for rel in m["files"]}
    (root / MANIFEST).write_text(json.dumps(m, indent=2, sort_keys=True))


def test_no_ground_truth_between_explore_and_score(run, tmp_path):
    """The default offline perception (perception=fast = classical + tinyvlm) reads no instance buffer:
    with the explore artifact's and the goal images' instance buffers replaced by garbage, perceive,
    memory, vlmaps and localize give byte-identical masks, features and predictions."""
    import shutil

    import zarr

    arts, _, _ = run
    assert arts["perceive"].attrs["segmenter"] == "classical" and arts["perceive"].attrs["encoder"].startswith("tinyvlm")
    dirty = tmp_path / "dirty"
    for stage in ("explore", "goals", "reconstruct"):
        shutil.copytree(Path(arts[stage].path), dirty / "tiny" / stage / arts[stage].key)
    rng = np.random.default_rng(123)
    garbage = {}
    for stage, group in (("explore", "frames.zarr"), ("goals", "goal_images.zarr")):
        root = dirty / "tiny" / stage / arts[stage].key
        a = zarr.open_group(str(root / group), mode="r+")["instance"]
        before = np.asarray(a[...])
        a[...] = rng.integers(-1, 500, size=a.shape).astype(a.dtype)
        garbage[stage] = np.asarray(a[...])
        assert (garbage[stage] != before).mean() > 0.5
        _reseal(root)  # the verified cache would otherwise (rightly) call the tampered artifact damaged
    cfg = compose(fast_overrides() + [f"paths.artifacts={dirty}", "runtime.progress=false"])
    b = run_target(cfg, "localize", report=lambda s: None)
    assert b["explore"].key == arts["explore"].key and Path(b["perceive"].path).is_relative_to(dirty)
    # the tampered artifacts were served, not recomputed: the garbage is what perceive and localize saw
    np.testing.assert_array_equal(b["explore"].zarr("frames")["instance"][...], garbage["explore"])
    np.testing.assert_array_equal(b["goals"].zarr("goal_images")["instance"][...], garbage["goals"])
    np.testing.assert_array_equal(arts["perceive"].zarr("masks")["labels"][:], b["perceive"].zarr("masks")["labels"][:])
    assert arts["perceive"].arrow("masks").equals(b["perceive"].arrow("masks"))      # areas, scores, fp16 features
    assert arts["localize"].arrow("goal_embeddings").equals(b["localize"].arrow("goal_embeddings"))
    assert arts["localize"].arrow("predictions").equals(b["localize"].arrow("predictions"))


#: parquet columns that hold wall-clock timings (the only content allowed to differ between two runs)
TIMING_COLUMNS = {"seconds", "encode_ms", "lookup_ms"}

_RECOMPUTE = """
import sys
from pipeline.runner import compose, run_target
root, stage, *over = sys.argv[1:]
cfg = compose(over + [f"paths.artifacts={root}", "runtime.progress=false"])
msgs = []
arts = run_target(cfg, stage, report=msgs.append)
assert [m for m in msgs if "computing" in m] == [f"[{stage}] computing {arts[stage].key}"], msgs
print(arts[stage].path)
"""


def artifact_contents(path: Path) -> dict[str, bytes]:
    """Every file of an artifact but its manifest: raw bytes, parquet tables without timing columns."""
    import pyarrow.parquet as pq

    out = {}
    for f in sorted(Path(path).rglob("*")):
        if not f.is_file() or f.name == "manifest.json":
            continue
        rel = f.relative_to(path).as_posix()
        if f.suffix == ".parquet":
            t = pq.read_table(f)
            t = t.drop([c for c in t.column_names if c in TIMING_COLUMNS])
            out[rel] = repr(t.schema).encode() + b"\n" + repr(t.to_pydict()).encode()
        else:
            out[rel] = f.read_bytes()
    return out


def test_every_stage_same_bytes_from_cache(run, tmp_path):
    """One result per key: each stage recomputed in a fresh process from its upstream read back from
    the store gives the same files, byte for byte, as the run that computed everything in one process."""
    import shutil
    import subprocess
    import sys

    arts, _, root = run
    scene = arts["explore"].manifest["scene"]
    registry_inputs = {n: list(a.manifest["upstream"]) for n, a in arts.items()}
    differing = {}
    for stage, art in arts.items():
        closure, todo = set(), list(registry_inputs[stage])
        while todo:
            u = todo.pop()
            if u not in closure:
                closure.add(u)
                todo += registry_inputs[u]
        other = tmp_path / stage
        for u in closure:
            shutil.copytree(arts[u].path, other / scene / u / arts[u].key)
        r = subprocess.run([sys.executable, "-c", _RECOMPUTE, str(other), stage, *fast_overrides()],
                           capture_output=True, text=True, cwd=ROOT, timeout=1800)
        assert r.returncode == 0, r.stderr[-3000:]
        again = Path(r.stdout.strip().splitlines()[-1])
        assert again.name == art.key
        a, b = artifact_contents(art.path), artifact_contents(again)
        assert sorted(a) == sorted(b), stage
        bad = [f for f in a if a[f] != b[f]]
        if bad:
            differing[stage] = bad
    assert not differing, f"files that differ between in-process and cached upstream: {differing}"


_RETHREAD = """
import sys
from pipeline import runner
root, threads, *over = sys.argv[1:]
cfg = runner.compose(over + [f"paths.artifacts={root}", "runtime.progress=false", f"runtime.torch_threads={threads}"])
runner.configure_threads(cfg)
import torch
assert torch.get_num_threads() == int(threads)
arts = runner.run_target(cfg, "localize", report=lambda s: None)
for n in ("reconstruct", "memory", "vlmaps", "localize"):
    print(n, arts[n].manifest["torch_threads"], arts[n].path)
"""


def test_thread_count_gives_the_same_bytes(run, tmp_path):
    """1 and 2 threads (torch intra-op and the numba kernels, which follow it) give identical reconstruct,
    memory, vlmaps and localize artifacts: the key, which ignores runtime.torch_threads, can be shared by
    machines with different core counts."""
    import shutil
    import subprocess
    import sys

    arts, _, root = run
    scene = arts["explore"].manifest["scene"]
    main_threads = int(arts["reconstruct"].manifest["torch_threads"])
    for threads in sorted({1, 2} - {main_threads}):
        other = tmp_path / f"threads{threads}"
        for u in ("explore", "perceive", "goals"):
            shutil.copytree(arts[u].path, other / scene / u / arts[u].key)
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
        r = subprocess.run([sys.executable, "-c", _RETHREAD, str(other), str(threads), *fast_overrides()],
                           capture_output=True, text=True, cwd=ROOT, timeout=1800, env=env)
        assert r.returncode == 0, r.stderr[-3000:]
        got = {ln.split()[0]: (int(ln.split()[1]), Path(ln.split()[2])) for ln in r.stdout.strip().splitlines()[-4:]}
        for stage, (t, path) in got.items():
            assert t == threads and path.name == arts[stage].key
            a, b = artifact_contents(arts[stage].path), artifact_contents(path)
            assert sorted(a) == sorted(b), stage
            bad = [f for f in a if a[f] != b[f]]
            assert not bad, f"{stage}: {main_threads} vs {threads} threads differ in {bad}"


def test_diagnosis_rebuilds_the_memory_and_explains_every_miss(run, tmp_path):
    from pipeline.eval.diagnose import CAUSES, diagnose_house, picture

    arts, _, root = run
    cfg = compose(fast_overrides() + [f"paths.artifacts={root}", "runtime.progress=false"])
    pg = arts["score"].table("per_goal")
    missed = set(pg.loc[(pg["method"] == "lagmemo") & ~pg["success"].astype(bool), "goal_id"])
    assert missed, "the tiny house should give LagMemo some misses to diagnose"
    rows, ctx = diagnose_house(arts, cfg, 5)        # raises if the rebuilt memory differs from the stored one
    assert {r["goal_id"] for r in rows} == missed
    for r in rows:
        assert r["cause"] in CAUSES
        assert r["to_main"] + r["to_other"] + r["unmatched"] == r["n_target_masks"]
        assert 0.0 <= r["purity"] <= 1.0 and 0.0 <= r["language_purity"] <= 1.0
        parts = r["purity"] + r["share_structure"] + r["share_other_objects"] + r["share_unseen"]
        assert r["main_entry"] < 0 or abs(parts - 1.0) < 1e-9
        assert r["rank"] == -1 or 1 <= r["rank"] <= r["n_entries_ranked"]
    # the recovered pairs are the memory's own: a kept entry's language feature is the mean of its masks' features
    pe, pr = ctx["pairs"]
    cb = ctx["codebook"].to_pandas()
    assert cfg.memory.association.weighting == "mean"
    for e, f in zip(cb["entry"][cb["keep"]].head(20), cb["feature"][cb["keep"]].head(20)):
        mean = ctx["mask_features"][pr[pe == e]].mean(0)
        np.testing.assert_allclose(mean / np.linalg.norm(mean), np.asarray(f, np.float64), atol=2e-3)
    png = picture(tmp_path / "miss.png", {**rows[0], "house": "tiny"}, ctx)
    assert png.stat().st_size > 10_000
