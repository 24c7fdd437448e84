"""The explore and goals stages through the runner: artifact schema (docs/architecture.md) and the
GOAT-Core export -> read-back round trip through the same stages."""

import numpy as np
import pyarrow as pa
import pytest

from pipeline.runner import compose, run_target
from pipeline.world.export_goat import export_artifacts, export_scene_id
from pipeline.world.goat_core import read_poses, short_id
from pipeline.world.tables import c2w_from_trajectory


@pytest.fixture(scope="module")
def tiny_arts(tmp_path_factory):
    root = tmp_path_factory.mktemp("artifacts")
    cfg = compose(["scene=tiny", f"paths.artifacts={root}", "runtime.progress=false"])
    arts = run_target(cfg, "explore")
    arts.update(run_target(cfg, "goals"))
    return cfg, arts, root


def test_explore_artifact_schema(tiny_arts):
    cfg, arts, _ = tiny_arts
    ex = arts["explore"]
    fr = ex.zarr("frames")
    F = fr["rgb"].shape[0]
    H, W = ex.attrs["intrinsics"]["height"], ex.attrs["intrinsics"]["width"]
    assert fr["rgb"].shape == (F, H, W, 3) and fr["rgb"].dtype == np.uint8
    assert fr["depth"].shape == (F, H, W) and fr["depth"].dtype == np.float16
    assert fr["instance"].shape == (F, H, W) and fr["instance"].dtype == np.int32
    for k in ("intrinsics", "depth_range", "source", "floor_y"):
        assert k in ex.attrs
    assert ex.attrs["source"] == "procedural" and ex.attrs["depth_range"] == [0.5, 5.0]
    tr = ex.arrow("trajectory")
    assert tr.column_names == ["frame", "t", "c2w", "qx", "qy", "qz", "qw", "px", "py", "pz", "action"]
    ct = tr.schema.field("c2w").type
    assert pa.types.is_fixed_size_list(ct) and ct.list_size == 16 and ct.value_type == pa.float64()
    assert tr.num_rows == F
    c2w = c2w_from_trajectory(tr)
    np.testing.assert_allclose(c2w[:, 1, 3], cfg.scene.camera.height_m)
    inst = ex.table("instances")
    for col in ("instance_id", "category", "room", "attributes", "color", "split", "is_structure",
                "box_min", "box_max", "center"):
        assert col in inst.columns
    ids = np.unique(np.asarray(fr["instance"]))
    assert set(ids) - {-1} <= set(inst.instance_id)
    structure = inst[inst.is_structure]
    assert set(structure.category) == {"wall", "floor", "ceiling"}
    assert set(structure.instance_id) & set(ids)              # walls / floors are seen and labelled
    m = ex.zarr("map")
    for k in ("navigable", "seen", "occupied"):
        assert m[k].dtype == bool and m[k].shape == m["navigable"].shape
    assert "origin_xz" in m.attrs and m.attrs["cell_m"] == 0.05
    assert ex.file("topdown.png").stat().st_size > 0
    assert ex.attrs["coverage"] >= 0.95


def test_goals_artifact_schema(tiny_arts):
    _, arts, _ = tiny_arts
    g = arts["goals"]
    t = g.arrow("goals")
    for col in ("goal_id", "episode", "subtask", "modality", "query", "category", "image_index", "positions",
                "instance_ids", "split", "scorable", "note"):
        assert col in t.column_names
    pt = t.schema.field("positions").type
    assert pa.types.is_list(pt) and pa.types.is_fixed_size_list(pt.value_type)
    assert pt.value_type.list_size == 3 and pt.value_type.value_type == pa.float32()
    df = t.to_pandas()
    assert len(df) == 60 and set(df.modality) == {"object", "text", "image"}
    gi = g.zarr("goal_images")
    img = df[df.modality == "image"]
    assert gi["rgb"].shape[0] == len(img) == gi["instance"].shape[0] == gi["c2w"].shape[0]
    for r in img.itertuples():
        assert (np.asarray(gi["instance"][r.image_index]) == r.instance_ids[0]).any()
    assert "intrinsics" in g.attrs


def test_goat_core_export_reads_back_through_the_stages(tiny_arts, tmp_path):
    cfg, arts, root = tiny_arts
    sid = export_scene_id(cfg.scene)
    res = export_artifacts(arts["explore"], arts["goals"], tmp_path / "goat", sid)
    intr = res["intrinsics"]
    gintr = arts["goals"].attrs["intrinsics"]
    over = [f"scene=5cd", "scene.name=tiny_goat", f"scene.full_id={sid}", f"paths.goat_core={tmp_path / 'goat'}",
            f"scene.queries_dir={tmp_path / 'goat' / 'queries'}", f"paths.artifacts={root}", "runtime.progress=false",
            f"scene.camera.width={intr.width}", f"scene.camera.height={intr.height}", f"scene.camera.fx={intr.fx}",
            f"scene.camera.fy={intr.fy}", f"scene.camera.cx={intr.cx}", f"scene.camera.cy={intr.cy}",
            "scene.camera.resolution_scale=1.0", f"scene.goals.camera.width={gintr['width']}",
            f"scene.goals.camera.height={gintr['height']}", "scene.goals.camera.resolution_scale=1.0"]
    back = run_target(compose(over), "explore")
    back.update(run_target(compose(over), "goals"))
    a, b = arts["explore"], back["explore"]
    assert b.attrs["source"] == "goat_core"
    assert abs(b.attrs["floor_y"] - a.attrs["floor_y"]) < 1e-9          # camera 0.88 m above the floor
    mb = b.zarr("map")
    seen_b = np.asarray(mb["seen"]).sum() * float(mb.attrs["cell_m"]) ** 2
    seen_a = np.asarray(a.zarr("map")["seen"]).sum() * 0.05 ** 2
    assert abs(seen_b - seen_a) < 0.1 * seen_a                           # same depth -> same explored area
    assert np.asarray(mb["navigable"]).any()
    np.testing.assert_array_equal(np.asarray(b.zarr("frames")["rgb"]), np.asarray(a.zarr("frames")["rgb"]))
    np.testing.assert_array_equal(np.asarray(b.zarr("frames")["depth"]), np.asarray(a.zarr("frames")["depth"]))
    np.testing.assert_allclose(c2w_from_trajectory(b.arrow("trajectory")), c2w_from_trajectory(a.arrow("trajectory")),
                               atol=1e-12)
    ga, gb = arts["goals"].table("goals"), back["goals"].table("goals")
    assert ga[["goal_id", "modality", "query", "category"]].equals(gb[["goal_id", "modality", "query", "category"]])
    for pa_, pb_ in zip(ga.positions, gb.positions):
        np.testing.assert_allclose(np.stack(pb_), np.stack(pa_))
    assert gb.scorable.all()
    np.testing.assert_array_equal(np.asarray(back["goals"].zarr("goal_images")["rgb"]),
                                  np.asarray(arts["goals"].zarr("goal_images")["rgb"]))


def test_export_command_writes_the_goat_core_layout(tiny_arts, tmp_path, capsys):
    from pipeline.world.export_goat import main

    cfg, arts, root = tiny_arts
    assert main(["scene=tiny", f"paths.artifacts={root}", "runtime.progress=false"]) == 2   # out= is required
    rc = main([f"out={tmp_path}", "scene=tiny", f"paths.artifacts={root}", "runtime.progress=false"])
    assert rc == 0
    sid = export_scene_id(cfg.scene)
    n = arts["explore"].attrs["n_frames"]
    rec = tmp_path / "dataset" / short_id(sid).lower()                 # the reference layout, w first
    assert len((rec / "local_pos.txt").read_text().splitlines()) == n
    assert len(list((rec / "rgb").glob("img*.png"))) == n
    assert read_poses(rec / "local_pos.txt").order == "wxyz"
    subtasks = list((tmp_path / "queries" / sid.split("-", 1)[1]).glob("*/*"))
    assert len(subtasks) == 60
    assert "paths.goat_core=" in capsys.readouterr().out
