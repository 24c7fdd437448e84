"""The plain-PyTorch all-MiniLM-L6-v2 forward equals transformers' BertModel with mean pooling."""

import numpy as np
import pytest
import torch

from pipeline.errors import UserError
from pipeline.perception.text import MiniLMTextEncoder, minilm_path

TEXTS = ["chair", "a blue leather sofa", "the lamp next to the bed in the bedroom", "", "TV"]


def test_matches_transformers_reference(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    transformers = pytest.importorskip("transformers")
    p = str(minilm_path())
    tok = transformers.AutoTokenizer.from_pretrained(p)
    model = transformers.AutoModel.from_pretrained(p).eval()
    x = tok(TEXTS, padding=True, return_tensors="pt")
    with torch.no_grad():
        h = model(**x).last_hidden_state
    m = x["attention_mask"][..., None].float()
    ref = torch.nn.functional.normalize((h * m).sum(1) / m.sum(1), dim=-1).numpy()
    got = MiniLMTextEncoder().encode_text(TEXTS)
    np.testing.assert_allclose(got, ref, atol=2e-5)


def test_normalised_cached_and_independent_of_batch():
    e = MiniLMTextEncoder()
    a = e.encode_text(TEXTS)
    assert a.shape == (5, 384) and a.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(a[1], e.encode_text(["a blue leather sofa"])[0])
    np.testing.assert_array_equal(a[::-1], MiniLMTextEncoder().encode_text(TEXTS[::-1]))
    assert e.encode_text([]).shape == (0, 384)
    assert a[0] @ a[1] < 0.9                          # different texts, different embeddings
    with pytest.raises(UserError):
        e.encode_text("chair")


def test_embedding_independent_of_what_was_encoded_before(monkeypatch):
    """One result per key: a text's embedding is the same bytes encoded alone in a fresh cache or
    after (and among) hundreds of texts of its token length on two threads."""
    from pipeline.perception import text as text_mod

    colours = ["red", "blue", "green", "white", "black", "brown", "grey", "pink", "gold", "tan"]
    things = ["chair", "table", "lamp", "bed", "sofa", "desk", "door", "plant", "clock", "shelf"]
    many = [f"a {c} {t}" for c in colours for t in things]
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        monkeypatch.setattr(text_mod, "_EMBEDDINGS", {})
        alone = MiniLMTextEncoder().encode_text(["a red chair"])[0]
        monkeypatch.setattr(text_mod, "_EMBEDDINGS", {})
        among = MiniLMTextEncoder().encode_text(many)[many.index("a red chair")]
    finally:
        torch.set_num_threads(threads)
    assert alone.tobytes() == among.tobytes()
