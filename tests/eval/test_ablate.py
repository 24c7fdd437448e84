"""Ablation table assembly with an injected runner (no pipeline run)."""

import pandas as pd

from pipeline.eval.ablate import VARIANTS, ablation_markdown, ablation_rows


class FakeArt:
    def __init__(self, key, attrs=None, scores=None):
        self.key, self.attrs, self._scores = key, attrs or {}, scores

    def table(self, name):
        assert name == "scores"
        return self._scores


def fake_scores(method, base):
    rows = [{"method": method, "modality": m, "n": 4, "success": base, "mean_best_distance_m": 1.0}
            for m in ("object", "text", "image", "average")]
    rows += [{"method": "vlmaps", "modality": m, "n": 4, "success": 0.25, "mean_best_distance_m": 2.0}
             for m in ("object", "text", "image", "average")]
    return pd.DataFrame(rows)


def test_ablation_rows_and_markdown():
    seen = []

    def compose(ov):
        seen.append(ov)
        return ov

    def run(cfg, stage):
        assert stage == "score"
        if "recon.keyframes=false" in cfg:
            name, base, psnr = "lagmemo-no-keyframes", 0.5, 25.0
        elif "memory.label=paper-codebook" in cfg:
            name, base, psnr = "lagmemo-paper-codebook", 0.5, 30.0
        elif "memory.quantizer=autoencoder" in cfg:
            name, base, psnr = "lagmemo-autoencoder", 0.25, 30.0
        else:
            name, base, psnr = "lagmemo", 0.75, 30.0
        return {"score": FakeArt("k" + name, scores=fake_scores(name, base)), "reconstruct": FakeArt("r", {"mean_psnr": psnr})}

    rows = ablation_rows(["scene=tiny"], run=run, compose=compose)
    assert seen == [["scene=tiny"] + v for v in VARIANTS.values()]
    by = {(r["variant"], r["method"]): r for r in rows}
    assert by[("full", "lagmemo")]["average"] == 0.75 and by[("full", "vlmaps")]["mean_psnr"] is None
    assert by[("no-keyframes", "lagmemo-no-keyframes")]["mean_psnr"] == 25.0
    assert by[("autoencoder", "lagmemo-autoencoder")]["object"] == 0.25
    assert by[("paper-codebook", "lagmemo-paper-codebook")]["average"] == 0.5
    md = ablation_markdown(rows, "tiny", ["scene=tiny"])
    assert "| no-keyframes | lagmemo-no-keyframes | 25.00 | 50.0 | 50.0 | 50.0 | 50.0 | 4 |" in md
    assert "| full | vlmaps | - | 25.0 |" in md
