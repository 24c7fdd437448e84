import numpy as np
import torch

from pipeline.memory.association import pair_scores


def test_pair_scores_by_hand():
    # 4 pixels; entry 0 covers pixels 0,1; entry 1 covers pixel 3; mask 0 = pixels 0,1,2; mask 1 = pixel 3
    sil = torch.tensor([[1, 0], [1, 0], [0, 0], [0, 1]], dtype=torch.bool)
    labels = torch.tensor([0, 0, 0, 1])
    inst = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    mask_inst = torch.tensor([[0.9, 0.0], [1.0, 0.0]])
    scores, iou = pair_scores(sil, labels, 2, inst, mask_inst)
    assert torch.allclose(iou, torch.tensor([[2 / 3, 0.0], [0.0, 1.0]]))
    # L1: e0-m0 0.1 -> 0.9; e1-m1 2.0 -> clamp 0
    assert torch.allclose(scores, torch.tensor([[2 / 3 * 0.9, 0.0], [0.0, 0.0]]))
    s_mean, _ = pair_scores(sil, labels, 2, inst, mask_inst, distance="l1_mean")
    assert torch.isclose(s_mean[1, 1], torch.tensor(0.0))  # L1 mean 1.0 -> 0


def test_each_entry_gets_its_blobs_feature(two_blobs, two_blob_memory):
    _, blob, feats = two_blobs
    tb = two_blob_memory.codebook.to_pandas()
    kept = tb[tb["keep"]]
    assert len(kept) >= 2
    entry = two_blob_memory.features["entry"]
    covered = set()
    for _, row in kept.iterrows():
        b = int(np.bincount(blob[entry == row["entry"]]).argmax())
        f = np.asarray(row["feature"], dtype=np.float32)
        assert f @ feats[b] > 0.99, f"entry {row['entry']} of blob {b} has the wrong language feature"
        covered.add(b)
        assert row["occupancy"] >= 2
    assert covered == {0, 1}


def test_dropped_entries_were_seen_fewer_than_min_occupancy(two_blob_memory):
    tb = two_blob_memory.codebook.to_pandas()
    assert ((tb["occupancy"] >= 2) == tb["keep"]).all()


def test_occupancy_counts_the_association_views_not_the_training_views(two_blobs, make_config):
    from dataclasses import replace

    from pipeline.memory.build import build_memory

    inputs, _, _ = two_blobs
    cfg = make_config(**{"association.min_occupancy": 5})
    # train on 3 of the 6 views; associate on all 6 -> each blob is matched in >= 5 views
    both = replace(inputs, views=inputs.views[::2], assoc_views=inputs.views)
    tb = build_memory(both, cfg).codebook.to_pandas()
    assert tb["keep"].sum() >= 2 and tb["occupancy"].max() >= 5
    only_training = replace(inputs, views=inputs.views[::2], assoc_views=None)
    tb = build_memory(only_training, cfg).codebook.to_pandas()
    assert tb["occupancy"].max() <= 3 and not tb["keep"].any()


def test_sparse_pair_scores_equal_dense():
    from pipeline.memory.association import pair_scores_sparse

    g = torch.Generator().manual_seed(1)
    sil = torch.rand(50, 7, generator=g) > 0.7
    labels = torch.randint(-1, 4, (50,), generator=g)
    inst, mask_inst = torch.rand(7, 3, generator=g), torch.rand(4, 3, generator=g)
    pix, ent = sil.nonzero(as_tuple=True)
    dense_scores, dense_iou = pair_scores(sil, labels, 4, inst, mask_inst, "l1_mean")
    # reference: IoU by explicit sets
    for e in range(7):
        for m in range(4):
            a, b = sil[:, e], labels == m
            ref = (a & b).sum() / max(int((a | b).sum()), 1)
            assert torch.isclose(dense_iou[e, m], ref.float())
    s, i = pair_scores_sparse(pix, ent, 7, labels, 4, inst, mask_inst, "l1_mean")
    assert torch.equal(s, dense_scores) and torch.equal(i, dense_iou)
