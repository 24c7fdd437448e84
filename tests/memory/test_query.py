import numpy as np
import pytest

from pipeline.errors import UserError
from pipeline.memory.build import build_memory, write_memory
from pipeline.memory.ply import read_memory_ply
from pipeline.memory.query import MemoryIndex
from pipeline.memory.ranking import distinct_top_k
from pipeline.store import Store

BLOB_CENTRES = np.array([[-0.8, 0.0, 4.0], [0.8, 0.0, 4.0]])


def _artifact(tmp_path, build, inputs, key="k"):
    store = Store(tmp_path)
    w = store.begin("toy", "memory", key)
    write_memory(w, build, inputs.gaussians.means.numpy())
    return store.commit(w, {"key": key, "stage": "memory"})


def test_query_returns_the_right_blob_first(tmp_path, two_blobs, two_blob_memory):
    inputs, _, feats = two_blobs
    index = MemoryIndex.from_artifact(_artifact(tmp_path, two_blob_memory, inputs))
    for b in (0, 1):
        xyz, scores = index.query(feats[b], top_k=5)
        assert xyz.dtype == np.float32 and scores.dtype == np.float32 and xyz.shape[1] == 3
        assert np.linalg.norm(xyz[0] - BLOB_CENTRES[b]) < 0.15
        assert scores[0] > 0.99
        # nms_radius = 1 m: the second slot goes to the other blob (1.6 m away), not a twin entry
        assert np.linalg.norm(xyz[1] - BLOB_CENTRES[1 - b]) < 0.15


def test_artifact_storage_types(tmp_path, two_blobs, two_blob_memory):
    inputs, blob, _ = two_blobs
    art = _artifact(tmp_path, two_blob_memory, inputs)
    fz = art.zarr("features")
    assert fz["feature"].dtype == np.float16 and fz["feature"].shape == (len(blob), 6)
    assert fz["entry"].dtype == np.int16 and fz["coarse"].dtype == np.int16
    cb = art.arrow("codebook")
    import pyarrow as pa
    assert cb.schema.field("feature").type.equals(pa.list_(pa.float16(), 16))
    assert "centroid" not in cb.schema.names and "query" not in art.attrs   # query settings live in localize
    assert cb.schema.field("inst_feature").type.equals(pa.list_(pa.float32(), 6))
    means, cols, entry = read_memory_ply(art.file("memory.ply"))
    assert np.allclose(means, inputs.gaussians.means.numpy()) and np.array_equal(entry, fz["entry"][:])
    assert art.attrs["quantizer"] == "codebook" and art.attrs["keyframes"] is True


def test_distinct_top_k_by_hand():
    loc = np.array([[0, 5, 0], [0.3, 0, 0], [3, 0, 0], [3.2, 1, 0.1], [9, 0, 0]], dtype=np.float32)
    order = np.arange(5)
    # entries 0 and 1 are 0.3 m apart on the ground plane (y ignored): 1 is skipped; 3 is 0.22 m from 2
    assert distinct_top_k(order, loc, 3, radius=1.0).tolist() == [0, 2, 4]
    assert distinct_top_k(order, loc, 3, radius=0.0).tolist() == [0, 1, 2]   # the paper's plain top-k
    # fewer distinct locations than k: the skipped ones fill up, in order
    assert distinct_top_k(order, loc, 5, radius=1.0).tolist() == [0, 2, 4, 1, 3]


def test_query_rejects_bad_embeddings(tmp_path, two_blobs, two_blob_memory):
    inputs, _, feats = two_blobs
    index = MemoryIndex.from_artifact(_artifact(tmp_path, two_blob_memory, inputs))
    with pytest.raises(UserError):
        index.query(np.ones(7, np.float32))
    with pytest.raises(UserError):
        index.query(np.zeros(16, np.float32))


def test_autoencoder_variant_same_api(tmp_path, two_blobs, make_config):
    inputs, _, feats = two_blobs
    build = build_memory(inputs, make_config(quantizer="autoencoder"))
    art = _artifact(tmp_path, build, inputs, key="ae")
    assert art.attrs["quantizer"] == "autoencoder"
    index = MemoryIndex.from_artifact(art, {"autoencoder": {"min_cluster_gaussians": 3}})   # localize.lagmemo
    assert index.quantizer == "autoencoder" and index.min_cluster == 3
    for b in (0, 1):
        xyz, scores = index.query(feats[b], top_k=5)
        assert 1 <= len(xyz) <= 5 and xyz.dtype == np.float32
        assert np.linalg.norm(xyz[0] - BLOB_CENTRES[b]) < 0.35


def test_entry_locations_follow_the_query_config_not_the_artifact(tmp_path):
    """Locations are computed at query time from features.zarr under localize.lagmemo, so a
    query setting changes the answer without rebuilding the memory. One entry: three opaque Gaussians
    at x = 0 and a faint one (opacity 0.05) at x = 10."""
    import pyarrow as pa

    store = Store(tmp_path)
    w = store.begin("toy", "memory", "loc")
    means = np.array([[0, 0, 0], [0, 0, 0.1], [0.1, 0, 0], [10, 0, 0]], np.float32)
    w.write_arrays("features", {"entry": np.zeros(4, np.int16), "means": means,
                                "opacity": np.array([1, 1, 1, 0.05], np.float16)})
    w.write_table("codebook", pa.table({
        "entry": pa.array([0], pa.int16()),
        "feature": pa.FixedSizeListArray.from_arrays(pa.array(np.array([1, 0], np.float16)), 2),
        "keep": pa.array([True])}))
    w.attrs["quantizer"] = "codebook"
    art = store.commit(w, {"key": "loc", "stage": "memory"})
    q = np.array([1, 0], np.float32)
    x = lambda cfg: float(MemoryIndex.from_artifact(art, cfg).query(q, top_k=1)[0][0, 0])  # noqa: E731
    assert x(None) == pytest.approx(0.1 / 3, abs=1e-6)                      # default min_opacity 0.1
    assert x({"min_opacity": 0.0}) == pytest.approx(10.1 / 4, abs=1e-6)      # the faint one counts
    assert x({"min_opacity": 0.0, "location": "mode"}) == pytest.approx(0.1 / 3, abs=1e-6)
    with pytest.raises(UserError, match="localize.lagmemo"):
        MemoryIndex.from_artifact(art, {"no_such_key": 1})
