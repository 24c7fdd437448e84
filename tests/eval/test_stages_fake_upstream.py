"""The vlmaps, localize and score stages through the real runner, on hand-made upstream artifacts.

Scene: a flat 4 x 4 m floor (y = 0) seen by a downward camera from four
poses; a chair (instance 1) around (1, 1) and a table (instance 2) around
(3, 3) painted on the floor. Masks = instance buffer, mask features =
one-hot category vectors; the fake encoder maps text to the same vectors.
LagMemo's memory holds the chair and the floor but not the table, so its
text goal (the table) must fail as ``not_in_memory``; VLMaps sees both.
"""

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

import stages.localize
import stages.memory
import stages.score
import stages.vlmaps
from pipeline.camera import Intrinsics, backproject, look_at
from pipeline.runner import Stage, StageSpec, compose, run_target

INTR = Intrinsics(40, 30, 20.0, 20.0, 19.5, 14.5)
CAM_H = 1.5
POSES = [(1.0, 1.0), (3.0, 1.0), (1.0, 3.0), (3.0, 3.0)]
BOXES = {1: ((0.7, -0.1, 0.7), (1.3, 0.3, 1.3)), 2: ((2.7, -0.1, 2.7), (3.3, 0.3, 3.3))}
VEC = {"floor": [0, 0, 1, 0], "chair": [1, 0, 0, 0], "table": [0, 1, 0, 0]}
CAT = {0: "floor", 1: "chair", 2: "table"}
# the fake 4-d encoder knows only the scene's words, not VLMaps' label vocabulary: the threshold query, for
# object goals too (their shipped per-modality setting is the label-set query)
THRESHOLD = ["localize.vlmaps.mode=threshold", "localize.by_modality.object.vlmaps.mode=threshold"]


def instance_at(xz):
    inst = np.zeros(len(xz), np.int32)
    for i, (lo, hi) in BOXES.items():
        inside = (xz[:, 0] >= lo[0]) & (xz[:, 0] <= hi[0]) & (xz[:, 1] >= lo[2]) & (xz[:, 1] <= hi[2])
        inst[inside] = i
    return inst


def fake_explore(ctx):
    c2w = np.stack([look_at([x, CAM_H, z], [x, 0.0, z]) for x, z in POSES])
    depth = np.full((len(POSES), 30, 40), CAM_H, np.float16)
    inst = np.stack([instance_at(backproject(depth[i].astype(np.float32), INTR, c2w[i])[..., [0, 2]].reshape(-1, 2))
                     .reshape(30, 40) for i in range(len(POSES))])
    rgb = np.stack([np.full((30, 40, 3), 60, np.uint8)] * len(POSES))
    ctx.out.write_arrays("frames", {"rgb": rgb, "depth": depth, "instance": inst})
    ctx.out.write_table("trajectory", pa.table({
        "frame": pa.array(np.arange(len(POSES), dtype=np.int32)),
        "c2w": pa.FixedSizeListArray.from_arrays(pa.array(c2w.reshape(-1)), 16)}))
    ctx.out.write_table("instances", pd.DataFrame({
        "instance_id": [0, 1, 2], "category": ["floor", "chair", "table"],
        "box_min": [[0, -0.1, 0], list(BOXES[1][0]), list(BOXES[2][0])],
        "box_max": [[4, 0.0, 4], list(BOXES[1][1]), list(BOXES[2][1])]}))
    nav = np.ones((80, 80), bool)
    ctx.out.write_arrays("map", {"navigable": nav, "seen": nav, "occupied": ~nav},
                         attrs={"origin_xz": [0.025, 0.025], "cell_m": 0.05})
    ctx.out.attrs.update({"intrinsics": INTR.to_dict(), "floor_y": 0.0})


def fake_perceive(ctx):
    frames = ctx.inputs["explore"].zarr("frames")
    labels = np.asarray(frames["instance"][:]).astype(np.int16)
    ctx.out.write_arrays("masks", {"labels": labels, "frames": np.arange(len(labels), dtype=np.int32)})
    rows = [(f, m, np.array(VEC[CAT[m]], np.float16)) for f in range(len(labels)) for m in range(3)]
    ctx.out.write_table("masks", pa.table({
        "frame": pa.array([r[0] for r in rows], pa.int32()), "mask_id": pa.array([r[1] for r in rows], pa.int16()),
        "feature": pa.FixedSizeListArray.from_arrays(pa.array(np.concatenate([r[2] for r in rows]), pa.float16()), 4)}))
    ctx.out.attrs["dim"] = 4


def fake_goals(ctx):
    ctx.out.write_table("goals", pd.DataFrame({
        "goal_id": ["o_chair", "t_table", "i_chair", "skip"], "episode": 0, "subtask": [0, 1, 2, 3],
        "modality": ["object", "text", "image", "object"],
        "query": ["chair", "a wooden table to eat at", "", "chair"], "category": ["chair", "table", "chair", "chair"],
        "image_index": [-1, -1, 0, -1],
        "positions": [[[1.0, 0.1, 1.0]], [[3.0, 0.1, 3.0]], [[1.0, 0.1, 1.0]], [[1.0, 0.1, 1.0]]],
        "instance_ids": [[1], [2], [1], [1]], "split": "seen", "scorable": [True, True, True, False], "note": ""}))
    ctx.out.write_arrays("goal_images", {"rgb": np.zeros((1, 8, 8, 3), np.uint8), "depth": np.ones((1, 8, 8), np.float16),
                                         "instance": np.ones((1, 8, 8), np.int32), "c2w": np.eye(4)[None]})


def fake_reconstruct(ctx):
    means = np.concatenate([np.tile([1.0, 0.05, 1.0], (10, 1)), np.tile([0.2, 0.0, 3.8], (10, 1)),
                            np.tile([3.0, 0.05, 3.0], (10, 1))]).astype(np.float32)
    ctx.out.write_arrays("gaussians", {"means": means})
    ctx.out.attrs.update({"keyframes": True, "mean_psnr": 30.0})


def fake_memory(ctx):
    # table Gaussians (last 10) belong to no entry: the table is not in the memory
    entry = np.array([0] * 10 + [1] * 10 + [-1] * 10, np.int16)
    means = ctx.inputs["reconstruct"].zarr("gaussians")["means"][:]
    ctx.out.write_arrays("features", {"entry": entry, "means": means, "opacity": np.ones(len(entry), np.float16)})
    ctx.out.write_table("codebook", pa.table({
        "entry": pa.array([0, 1], pa.int16()),
        "feature": pa.FixedSizeListArray.from_arrays(pa.array(np.array(VEC["chair"] + VEC["floor"], np.float16)), 4),
        "keep": pa.array([True, True])}))
    ctx.out.attrs.update({"quantizer": "codebook", "keyframes": True})


class FakeEncoder:
    name, dim = "fake", 4
    reads_instance_buffer = True      # reads the goal picture's instance buffer, as the gt-fed sim_vlm ablation

    def encode_text(self, texts):
        return np.array([VEC["table"] if "table" in t else VEC[t] for t in texts], np.float32)

    def encode_image(self, rgb, instance=None, depth=None):
        vals, counts = np.unique(instance[instance >= 0], return_counts=True)
        return np.array(VEC[CAT[int(vals[np.argmax(counts)])]], np.float32)


def registry():
    fakes = {"explore": ((), fake_explore), "goals": ((), fake_goals), "perceive": (("explore",), fake_perceive),
             "reconstruct": (("explore",), fake_reconstruct), "memory": (("reconstruct",), fake_memory)}
    reg = {n: Stage(StageSpec(n, 1, inputs, ()), fn) for n, (inputs, fn) in fakes.items()}
    # the fake memory keyed like the real stage (its version and its config group)
    reg["memory"] = Stage(StageSpec("memory", stages.memory.SPEC.version, ("reconstruct",), stages.memory.SPEC.config),
                          fake_memory)
    for mod in (stages.vlmaps, stages.localize, stages.score):
        reg[mod.SPEC.name] = Stage(mod.SPEC, mod.run)
    return reg


@pytest.fixture(scope="module")
def arts(tmp_path_factory):
    import pipeline.perception

    mp = pytest.MonkeyPatch()
    mp.setattr(pipeline.perception, "build_encoder", lambda cfg=None, instances=None: FakeEncoder())
    root = tmp_path_factory.mktemp("artifacts")
    cfg = compose([f"paths.artifacts={root}", "runtime.progress=false", "baseline.pixel_stride=1", *THRESHOLD])
    try:
        yield run_target(cfg, "score", registry=registry(), report=lambda s: None)
    finally:
        mp.undo()


def test_vlmaps_grid_and_query(arts):
    from pipeline.baselines.vlmaps import VLMapIndex

    v = arts["vlmaps"]
    assert v.attrs["build_seconds"] >= 0 and v.attrs["cell_m"] == 0.05 and "query" not in v.attrs
    g = v.zarr("grid")
    assert g["feature"].dtype == np.float16 and g["feature"].shape[2] == 4
    xyz, s = VLMapIndex.from_artifact(v, {"mode": "threshold"}).query(np.array(VEC["table"], np.float32), 5)
    assert np.hypot(xyz[0, 0] - 3.0, xyz[0, 2] - 3.0) < 0.1 and s[0] > 0.9


def test_predictions_and_queries(arts):
    loc = arts["localize"]
    pred = loc.table("predictions")
    assert set(pred["method"]) == {"lagmemo", "vlmaps"} and "skip" not in set(pred["goal_id"])
    assert loc.attrs["n_skipped"] == 1 and loc.attrs["n_goals"] == 3
    assert pred["rank"].between(1, 5).all()
    q = loc.table("queries")
    assert len(q) == 6 and (q["lookup_ms"] >= 0).all()


def test_scores_failures_and_report(arts):
    sc = arts["score"]
    s = sc.table("scores").set_index(["method", "modality"])
    assert s.loc[("vlmaps", "average"), "success"] == 1.0 and s.loc[("vlmaps", "average"), "n"] == 3
    assert s.loc[("lagmemo", "object"), "success"] == 1.0 and s.loc[("lagmemo", "image"), "success"] == 1.0
    assert s.loc[("lagmemo", "text"), "success"] == 0.0
    assert s.loc[("lagmemo", "average"), "success"] == pytest.approx(2 / 3)
    f = sc.table("failures")
    assert list(f["goal_id"]) == ["t_table"] and list(f["reason"]) == ["not_in_memory"]
    md = sc.file("report.md").read_text()
    assert "| lagmemo | 100.0 | 0.0 | 100.0 | 66.7 |" in md and "| not_in_memory | 0 | 1 | 0 | 1 |" in md
    # the memory holds two entries: two predictions per goal, all goals fewer than 5
    assert "## Predictions returned per goal" in md and "| lagmemo | 2.00 / 100.0 | 2.00 / 100.0 | 2.00 / 100.0 | 2.00 / 100.0 |" in md
    assert s.loc[("lagmemo", "average"), "mean_predictions"] == 2.0
    for png in ("topdown_predictions.png", "success_bars.png"):
        assert sc.file(png).read_bytes()[:4] == b"\x89PNG"


def test_query_only_change_recomputes_localize_and_score_only(tmp_path, monkeypatch):
    """A sweep over query settings reuses the memory and the VLMaps grid."""
    import pipeline.perception

    monkeypatch.setattr(pipeline.perception, "build_encoder", lambda cfg=None, instances=None: FakeEncoder())
    base = [f"paths.artifacts={tmp_path}", "runtime.progress=false", *THRESHOLD]

    def run(extra):
        lines = []
        arts = run_target(compose(base + extra), "score", registry=registry(), report=lines.append)
        computed = {ln.split("]")[0][1:] for ln in lines if " computing " in ln}
        return arts, computed

    first, computed = run([])
    assert computed == set(registry())
    for query in (["localize.lagmemo.nms_radius=0.0", "localize.lagmemo.location=mode"],
                  ["localize.vlmaps.threshold_margin=0.2", "localize.vlmaps.smooth_sigma_cells=2.0"],
                  ["localize.vlmaps.closing_iters=0", "localize.lagmemo.min_opacity=0.5"]):
        arts, computed = run(query)
        assert computed == {"localize", "score"}, query
        assert all(arts[n].key == first[n].key for n in ("memory", "vlmaps", "reconstruct", "perceive"))
        node = arts["localize"].manifest["config"]["localize"]
        for o in query:
            k, v = o.split("=")
            _, method, leaf = k.split(".")
            assert str(node[method][leaf]) == v
    # and a memory setting still rebuilds the memory (the key sees it), not the grid
    arts, computed = run(["memory.codebook.k1=7"])
    assert computed == {"memory", "localize", "score"}


def test_candidates_table_beside_the_predictions(arts):
    loc = arts["localize"]
    pred, cand = loc.table("predictions"), loc.table("candidates")
    assert list(cand.columns) == list(pred.columns)
    assert set(cand["method"]) == {"lagmemo", "vlmaps"} and set(cand["goal_id"]) == set(pred["goal_id"])
    for (m, g), c in cand.groupby(["method", "goal_id"]):
        c = c.sort_values("rank")
        assert list(c["rank"]) == list(range(1, len(c) + 1)) and (c["score"].diff().dropna() <= 1e-6).all()
        xz = c[["x", "z"]].to_numpy()
        d = np.linalg.norm(xz[:, None] - xz[None], axis=-1)[np.triu_indices(len(xz), 1)]
        assert (d >= 1.0 - 1e-6).all(), (m, g)
    # LagMemo's memory holds two places (chair, floor entry): two candidates; the 4 x 4 m VLMaps map holds 5
    assert loc.attrs["mean_candidates"] == {"lagmemo": 2.0, "vlmaps": 5.0}
    assert loc.attrs["nav_candidates"] == 5 and loc.attrs["candidate_spacing_m"] == 1.0


def test_each_goal_is_answered_with_its_modality_setting(tmp_path, monkeypatch):
    """A text-only VLMaps setting no cell can pass (floor 2 > any cosine) empties the text goal's top-5 and leaves
    the object and image goals' as they were; the attrs record every modality's setting."""
    import pipeline.perception

    monkeypatch.setattr(pipeline.perception, "build_encoder", lambda cfg=None, instances=None: FakeEncoder())
    base = [f"paths.artifacts={tmp_path}", "runtime.progress=false", *THRESHOLD]
    plain = run_target(compose(base), "localize", registry=registry(), report=lambda s: None)["localize"]
    per = run_target(compose(base + ["++localize.by_modality.text.vlmaps.threshold_floor=2.0"]), "localize",
                     registry=registry(), report=lambda s: None)["localize"]
    a, b = plain.table("predictions"), per.table("predictions")
    va, vb = a[a["method"] == "vlmaps"], b[b["method"] == "vlmaps"]
    assert "t_table" in set(va["goal_id"]) and "t_table" not in set(vb["goal_id"])
    for g in ("o_chair", "i_chair"):
        pd.testing.assert_frame_equal(va[va["goal_id"] == g].reset_index(drop=True), vb[vb["goal_id"] == g].reset_index(drop=True))
    pd.testing.assert_frame_equal(a[a["method"] == "lagmemo"].reset_index(drop=True),
                                  b[b["method"] == "lagmemo"].reset_index(drop=True))
    s = per.attrs["query_settings"]["vlmaps"]
    assert s["text"]["threshold_floor"] == 2.0 and s["object"]["threshold_floor"] == s["image"]["threshold_floor"] == 0.0
