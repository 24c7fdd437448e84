"""The memory stage module on hand-made upstream artifacts (the two-blob scene), through the store."""

import numpy as np
import pyarrow as pa
import pytest
from omegaconf import OmegaConf

from pipeline.camera import invert_rigid
from pipeline.errors import UserError
from pipeline.memory.query import MemoryIndex
from pipeline.runner import StageContext
from pipeline.store import Store

BLOB_CENTRES = np.array([[-0.8, 0.0, 4.0], [0.8, 0.0, 4.0]])


def _fixed(a, typ):
    a = np.ascontiguousarray(a)
    return pa.FixedSizeListArray.from_arrays(pa.array(a.reshape(-1), type=typ), a.shape[1])


def _upstream(store, inputs):
    views, gs = inputs.views, inputs.gaussians
    intr = views[0].intr
    w = store.begin("toy", "explore", "e")
    c2w = np.stack([invert_rigid(v.viewmat.numpy().astype(np.float64)).reshape(16) for v in views])
    w.write_table("trajectory", pa.table({"frame": pa.array(np.arange(len(views), dtype=np.int32)),
                                          "c2w": _fixed(c2w, pa.float64())}))
    w.attrs["intrinsics"] = intr.to_dict()
    explore = store.commit(w, {"key": "e", "stage": "explore"})
    w = store.begin("toy", "perceive", "p")
    labels = np.stack([v.labels.numpy().astype(np.int16) for v in views])
    w.write_arrays("masks", {"labels": labels, "frames": np.arange(len(views), dtype=np.int32)})
    rows = []
    for f, v in enumerate(views):
        for m, r in enumerate(v.rows.tolist()):
            rows.append((f, m, int((v.labels == m).sum()), r))
    feats = inputs.mask_features.numpy()[[r for *_, r in rows]].astype(np.float16)
    w.write_table("masks", pa.table({
        "frame": pa.array([r[0] for r in rows], pa.int32()), "mask_id": pa.array([r[1] for r in rows], pa.int16()),
        "area": pa.array([r[2] for r in rows], pa.int32()),
        "bbox": _fixed(np.zeros((len(rows), 4), np.int32), pa.int32()),
        "score": pa.array(np.ones(len(rows), np.float32)), "feature": _fixed(feats, pa.float16())}))
    perceive = store.commit(w, {"key": "p", "stage": "perceive"})
    w = store.begin("toy", "reconstruct", "r")
    op = gs.opacity.numpy()
    w.write_arrays("gaussians", {"means": gs.means.numpy(), "rgb": gs.rgb.numpy(),
                                 "log_radius": np.log(gs.radius.numpy()), "logit_opacity": np.log(op / (1 - op))})
    w.attrs["keyframes"] = False
    reconstruct = store.commit(w, {"key": "r", "stage": "reconstruct"})
    return {"explore": explore, "perceive": perceive, "reconstruct": reconstruct}


def _cfg(make_config, **over):
    return OmegaConf.create({"memory": OmegaConf.structured(make_config(**over)),
                             "runtime": {"progress": False, "device": "cpu"}})


def _run(store, inputs, cfg, key="m"):
    from stages import memory as stage

    out = store.begin("toy", "memory", key)
    ctx = StageContext("toy", cfg, inputs, out, key, progress=False)
    summary = stage.run(ctx)
    return store.commit(out, {"key": key, "stage": "memory", "summary": summary})


def test_memory_stage_end_to_end(tmp_path, two_blobs, make_config):
    inputs, blob, feats = two_blobs
    store = Store(tmp_path)
    ups = _upstream(store, inputs)
    art = _run(store, ups, _cfg(make_config))
    assert art.attrs["keyframes"] is False and art.attrs["quantizer"] == "codebook"
    assert art.zarr("features")["entry"].shape == (len(blob),)
    xyz, scores = MemoryIndex.from_artifact(art).query(feats[1])
    assert np.linalg.norm(xyz[0] - BLOB_CENTRES[1]) < 0.15


def test_memory_stage_rejects_bad_config(tmp_path, two_blobs, make_config):
    inputs, _, _ = two_blobs
    store = Store(tmp_path)
    ups = _upstream(store, inputs)
    with pytest.raises(UserError, match="memory.quantizer"):
        _run(store, ups, _cfg(make_config, quantizer="pq"))


def test_bad_gaussians_are_user_errors():
    from pipeline.memory.data import GaussianScene
    m = np.zeros((3, 3), np.float32)
    with pytest.raises(UserError, match="NaN"):
        GaussianScene.from_arrays(np.full((3, 3), np.nan, np.float32), m, np.zeros(3), np.zeros(3))
    with pytest.raises(UserError, match="expected means"):
        GaussianScene.from_arrays(m, m, np.zeros(4), np.zeros(3))
    with pytest.raises(UserError, match="no Gaussians"):
        GaussianScene.from_arrays(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))


def test_label_resampling_keeps_pixel_centres():
    from pipeline.camera import Intrinsics
    from pipeline.memory.data import resample_labels
    src = Intrinsics.from_hfov(4, 2, 60.0)
    lab = np.array([[0, 1, 2, 3], [4, 5, 6, 7]])
    dst = src.scaled(0.5)                                   # 2 x 1: centres at source x = 0.5, 2.5 -> round
    out = resample_labels(lab, src, dst)
    assert out.tolist() == [[0, 2]]                         # numpy rounds half to even: 0.5 -> 0, 2.5 -> 2
    assert resample_labels(lab, src, src) is lab


def test_association_views_are_chosen_among_all_perceived_frames(tmp_path, two_blobs, make_config):
    inputs, _, _ = two_blobs
    store = Store(tmp_path)
    ups = _upstream(store, inputs)
    art = _run(store, ups, _cfg(make_config, **{"views.frame_stride": 2, "association.frame_stride": 1}))
    counts = art.attrs["counts"]
    assert counts["views"] == 3 and counts["association_views"] == 6
    art = _run(store, ups, _cfg(make_config, **{"views.frame_stride": 2, "association.max_views": 2}), key="m2")
    assert art.attrs["counts"]["association_views"] == 2
    with pytest.raises(UserError, match="memory.association.frame_stride"):
        _run(store, ups, _cfg(make_config, **{"association.frame_stride": 0}), key="m3")
