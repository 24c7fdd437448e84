"""Tiny-house navigation end to end (scene=tiny, every fast profile, nav=fast: one episode, three
subtasks), the no-ground-truth proof with garbage simulator buffers, and a killed navigate run.

Slow: the upstream pipeline of the tiny house is computed once in a temporary root (~1-2 min on
2 cores), navigation of six methods adds ~1 min.
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pipeline.runner import compose, compute_keys, load_registry, run_target

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def overrides(root) -> list[str]:
    return ["scene=tiny", "profile=fast", f"paths.artifacts={root}", "runtime.progress=false"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("nav_artifacts")
    cfg = compose(overrides(root))
    arts = run_target(cfg, "score_nav", report=lambda s: None)
    return arts, root, cfg


def test_tiny_episode_end_to_end(run):
    arts, root, cfg = run
    nav, sc = arts["navigate"], arts["score_nav"]
    sub = nav.table("subtasks")
    methods = ["lagmemo", "vlmaps", "frontier", "lagmemo_noverify", "oracle_goal", "oracle_candidates"]
    assert nav.attrs["methods"] == methods
    assert sub.groupby("method").size().to_dict() == {m: 3 for m in methods}
    assert sub["steps"].between(0, int(cfg.nav.max_steps)).all()
    assert set(sub["outcome"]) <= {"verified", "best_visited", "budget_best", "first_candidate", "budget", "no_frontier", "no_candidates"}
    assert (sub.loc[sub["method"] == "frontier", "n_candidates"] == 0).all()
    assert (sub.loc[sub["method"].isin(["lagmemo_noverify", "oracle_goal"]), "verify_calls"] == 0).all()
    assert (sub.loc[sub["method"] == "oracle_goal", "n_candidates"] == 1).all()
    # STOP issued exactly when the budget was not spent
    assert sub["stopped"].dtype == bool and (sub["stopped"] == (sub["outcome"] != "budget")).all()
    assert (sub.loc[~sub["stopped"], "steps"] == int(cfg.nav.max_steps)).all()
    # each episode starts at its seeded start pose, the same for every method; each subtask where the previous
    # one ended; the start lies on a navigable cell connected to the explored map
    starts = {int(e): tuple(p) for e, p in nav.attrs["start_poses"].items()}
    assert set(starts) == set(sub["episode"]) and nav.attrs["start_seed"] == int(cfg.nav.start_seed)
    for m, g in sub.groupby("method"):
        g = g.sort_values("subtask")
        ep = int(g["episode"].iloc[0])
        assert tuple(g[["start_x", "start_z", "start_yaw"]].iloc[0]) == pytest.approx(starts[ep])
        assert (g[["episode_start_x", "episode_start_z", "episode_start_yaw"]].to_numpy() == starts[ep]).all()
        assert np.allclose(g["start_x"].iloc[1:].to_numpy(), g["stop_x"].iloc[:-1].to_numpy())
    _start_is_navigable_and_connected(arts, cfg, starts)
    # the path driven equals the sum of the logged forward moves' displacements
    steps = nav.table("steps")
    for (m, gid), s in steps.groupby(["method", "goal_id"]):
        row = sub[(sub["method"] == m) & (sub["goal_id"] == gid)].iloc[0]
        xs = np.concatenate([[row["start_x"]], s["x"].to_numpy()])
        zs = np.concatenate([[row["start_z"]], s["z"].to_numpy()])
        assert np.hypot(np.diff(xs), np.diff(zs)).sum() == pytest.approx(row["path_m"], abs=1e-6)
    # only the two oracles read ground truth, and the report says so
    assert nav.attrs["reads_ground_truth"] == {m: m.startswith("oracle_") for m in methods}
    md = sc.file("report.md").read_text()
    assert "| oracle_goal (reads ground truth) |" in md and "| oracle_candidates (reads ground truth) |" in md
    assert "| lagmemo |" in md and "## Failure types" in md and "all SR lenient" in md
    per = sc.table("per_subtask")
    assert per["spl"].between(0, 1).all() and (per.loc[~per["success"], "spl"] == 0).all()
    # the three rules: primary and strict need STOP; primary implies lenient (same view points, same radius)
    assert not (per["success"] & ~per["stopped"]).any() and not (per["success_strict"] & ~per["stopped"]).any()
    assert (per.loc[per["success"], "d_stop"] <= float(cfg.nav.success_lenient_m) + 0.05).all()   # up to the FMM error
    assert (per.loc[per["success"], "d_stop_footprint"] <= float(cfg.nav.success_m)).all()
    assert set(per.loc[~per["success"], "failure"]) <= {"memory_indexing", "verification", "navigation"}
    assert (per.loc[per["success"], "failure"] == "").all()
    for png in sc.manifest["files"]:
        if png.endswith(".png"):
            assert sc.file(png).read_bytes()[:4] == b"\x89PNG"
    assert any(p.startswith("topdown_") for p in sc.manifest["files"]) and any(p.startswith("frames_") for p in sc.manifest["files"])


def _start_is_navigable_and_connected(arts, cfg, starts):
    """Every start pose lies on a navigable cell of the house connected to the explored map (scorer side)."""
    from scipy import ndimage

    from pipeline.nav.run import build_sim

    sim = build_sim(cfg.scene, cfg.explore)
    seen = np.asarray(arts["explore"].zarr("map")["seen"][:])
    lab, _ = ndimage.label(sim.navigable)
    for x, z, _ in starts.values():
        r, c = sim.grid.to_cell(x, z)
        assert sim.navigable[r, c] and (lab[seen & sim.navigable] == lab[r, c]).any()


def test_start_map_is_the_explorations_map(run):
    """Rebuilt from explore's depth frames and poses it matches the map explore wrote (up to the float16
    storage of depth and explore's collision marks)."""
    from pipeline.camera import Intrinsics
    from pipeline.nav.maps import map_from_exploration
    from pipeline.world.geometry import Grid
    from pipeline.world.tables import c2w_from_trajectory

    arts, root, cfg = run
    ex = arts["explore"]
    m = ex.zarr("map")
    grid = Grid(*m.attrs["origin_xz"], float(m.attrs["cell_m"]), tuple(m.attrs["shape"]))
    nm = map_from_exploration(ex.zarr("frames")["depth"], c2w_from_trajectory(ex.arrow("trajectory")), grid, cfg.explore,
                              float(ex.attrs["floor_y"]), Intrinsics.from_dict(ex.attrs["intrinsics"]), cfg.nav.map)
    seen, occ = np.asarray(m["seen"][:]), np.asarray(m["occupied_sensed"][:])
    assert (nm.explored == seen).mean() > 0.998
    assert (nm.occupied != occ).sum() <= 0.01 * occ.sum() + 2 * int(ex.attrs["collisions"])
    assert not np.array_equal(nm.occupied, np.asarray(m["occupied"][:]))       # not the house's obstacle map


def test_garbage_simulator_buffers_give_identical_trajectories(run, tmp_path, monkeypatch):
    """Every instance / category buffer the simulator holds is replaced with garbage; the agent's
    trajectories and stop poses stay byte-identical, and the garbage is what it was served. The proof covers
    the methods that claim no ground truth; the two oracles (true instance positions) are refused from its list."""
    import pipeline.nav.run as navrun
    from pipeline.errors import UserError
    from pipeline.nav.config import require_no_ground_truth

    arts, root, cfg = run
    agents = ["lagmemo", "vlmaps", "frontier", "lagmemo_noverify"]
    require_no_ground_truth(cfg.nav.methods, agents, "the no-ground-truth proof")
    for oracle in ("oracle_goal", "oracle_candidates"):
        with pytest.raises(UserError, match=oracle):
            require_no_ground_truth(cfg.nav.methods, agents + [oracle], "the no-ground-truth proof")
    dirty = tmp_path / "dirty"
    shutil.copytree(root / "tiny", dirty / "tiny", ignore=shutil.ignore_patterns("navigate", "score_nav"))
    real_build = navrun.build_sim
    served = []
    rng = np.random.default_rng(7)

    def garbage_sim(scene, explore_cfg, on_observe=None):
        sim = real_build(scene, explore_cfg, on_observe=lambda o: served.append(np.unique(o.instance)))
        r = sim.renderer
        r.tri_instance = rng.integers(1000, 2000, size=r.tri_instance.shape).astype(np.int32)
        for inst in sim.house.instances:
            inst.instance_id = int(rng.integers(1000, 2000))
            inst.category, inst.room, inst.colour, inst.material = "garbage", "nowhere", "plaid", "cheese"
        sim.house.room_map[:] = -7
        return sim

    monkeypatch.setattr(navrun, "build_sim", garbage_sim)
    cfg2 = compose(overrides(dirty) + [f"nav.compare=[{','.join(agents)}]"])
    b = run_target(cfg2, "navigate", report=lambda s: None)
    assert b["explore"].key == arts["explore"].key and Path(b["navigate"].path).is_relative_to(dirty)
    assert b["navigate"].attrs["methods"] == agents
    assert served, "no observation was served"
    vals = np.unique(np.concatenate(served))
    assert ((vals >= 1000) | (vals == -1)).all() and (vals >= 1000).any()     # the garbage was served
    mine = lambda t: t[t["method"].isin(agents)].reset_index(drop=True)
    cols = lambda t: mine(t).drop(columns=["seconds"])
    assert cols(arts["navigate"].table("subtasks")).equals(cols(b["navigate"].table("subtasks")))
    assert mine(arts["navigate"].table("steps")).equals(mine(b["navigate"].table("steps")))
    assert b["navigate"].attrs["start_poses"] == arts["navigate"].attrs["start_poses"]


def test_worker_processes_give_the_in_process_results(run, tmp_path):
    """nav.workers=2 (spawned processes over (method, episode) runs): the same key and the same tables."""
    arts, root, cfg = run
    other = tmp_path / "parallel"
    shutil.copytree(root / "tiny", other / "tiny", ignore=shutil.ignore_patterns("navigate", "score_nav"))
    b = run_target(compose(overrides(other) + ["nav.workers=2"]), "navigate", report=lambda s: None)["navigate"]
    assert b.key == arts["navigate"].key and b.attrs["workers"] == 2 and arts["navigate"].attrs["workers"] == 1
    cols = lambda t: t.drop(columns=["seconds"])
    assert cols(arts["navigate"].table("subtasks")).equals(cols(b.table("subtasks")))
    assert arts["navigate"].arrow("steps").equals(b.arrow("steps"))


def test_killed_navigate_run_leaves_no_complete_artifact(run, tmp_path):
    from pipeline.runner import store_for

    arts, root, cfg = run
    over = overrides(root) + ["nav.max_subtasks=0", "nav.max_episodes=0", "nav.max_steps=200"]
    cfg2 = compose(over)
    key = compute_keys(load_registry(), cfg2, "navigate")["navigate"]
    nav_dir = root / "tiny" / "navigate"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "pipeline", "stage=navigate", *over], cwd=ROOT, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        t0 = time.time()
        while not list(nav_dir.glob(f"{key}.tmp-*")) and time.time() - t0 < 120:
            time.sleep(0.2)
        assert list(nav_dir.glob(f"{key}.tmp-*")), "navigate never started writing"
        time.sleep(2.0)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    store = store_for(cfg2)
    assert store.get("tiny", "navigate", key) is None
    assert not (nav_dir / key).exists()
    kinds = {l["kind"] for l in store.leftovers("tiny") if key in str(l["path"])}
    assert kinds == {"tmp"}
