# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Inspecting LagMemo artifacts
#
# Every stage writes `artifacts/<scene>/<stage>/<key>/` with a `manifest.json`, zarr arrays and
# parquet tables. `open_artifact(scene, stage)` opens the latest run's artifact (or a given key).
# Run `make localize` first (or set `SCENE` / `LAGMEMO_ARTIFACTS` below).

# %%
import os

import matplotlib.pyplot as plt
import numpy as np

from pipeline.config import resolve_path
from pipeline.store import open_artifact

SCENE = os.environ.get("SCENE", "demo")
ROOT = resolve_path(os.environ.get("LAGMEMO_ARTIFACTS", "artifacts"))
art = {s: open_artifact(SCENE, s, root=ROOT)
       for s in ["explore", "goals", "perceive", "reconstruct", "memory", "vlmaps", "localize", "score"]}
for s, a in art.items():
    print(f"{s:12s} {a.key}  {a.manifest['wall_seconds']:7.1f}s  {a.manifest['size_bytes'] / 1e6:7.2f} MB")

# %% [markdown]
# ## A frame and its instance masks

# %%
frames = art["explore"].zarr("frames")
masks = art["perceive"].zarr("masks")
row = masks["frames"].shape[0] // 2
fi = int(masks["frames"][row])
rgb, depth, labels = frames["rgb"][fi], frames["depth"][fi].astype(np.float32), masks["labels"][row]
fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
ax[0].imshow(rgb); ax[0].set_title(f"frame {fi}")
ax[1].imshow(depth, cmap="viridis"); ax[1].set_title("depth (m)")
ax[2].imshow(rgb); ax[2].imshow(np.ma.masked_less(labels, 0), cmap="tab20", alpha=0.55); ax[2].set_title("masks")
for a in ax:
    a.axis("off")

# %% [markdown]
# ## Tables: trajectory, masks with features, codebook

# %%
traj = art["explore"].table("trajectory")
mask_table = art["perceive"].table("masks")
codebook = art["memory"].table("codebook")
print(traj.head(3)[["frame", "px", "py", "pz", "action"]])
print(mask_table.head(3)[["frame", "mask_id", "area", "score"]])
print(f"{len(codebook)} codebook entries; feature dim {len(codebook['feature'].iloc[0])}")

# %% [markdown]
# ## Top-down map with predictions, and the score table

# %%
from IPython.display import Image, display

score = art["score"]
for name in sorted(score.manifest["files"]):
    if name.endswith(".png") and "topdown" in name:
        display(Image(filename=str(score.file(name))))
        break
scores = score.table("scores")
print(scores.to_string(index=False))
scores

# %% [markdown]
# ## The same tables from polars and duckdb (fixed-size lists stay lists)

# %%
import duckdb
import polars as pl

path = str(art["perceive"].path / "masks.parquet")
print(pl.read_parquet(path).select(["frame", "mask_id", "feature"]).head(2))
print(duckdb.sql(f"select frame, count(*) as n from '{path}' group by frame order by frame limit 3").fetchall())
