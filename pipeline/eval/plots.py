"""Figures of the ``score`` stage: top-down prediction map and success bar chart (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.eval.metrics import MODALITIES

METHOD_MARKERS = {"vlmaps": "^"}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def pick_goals(goals: pd.DataFrame, per_modality: int) -> pd.DataFrame:
    """The first ``per_modality`` scorable goals of each modality (deterministic)."""
    g = goals[goals["scorable"].astype(bool)] if "scorable" in goals else goals
    return pd.concat([g[g["modality"] == m].head(per_modality) for m in MODALITIES], ignore_index=True)


def house_image(seen: np.ndarray | None, navigable: np.ndarray, occupied: np.ndarray) -> np.ndarray:
    """[Gz, Gx] u8 codes for :func:`topdown_predictions`: 0 unseen, 1 seen, 2 navigable, 3 occupied."""
    img = np.zeros(navigable.shape, np.uint8)
    if seen is not None:
        img[np.asarray(seen, bool)] = 1
    img[np.asarray(navigable, bool)] = 2
    img[np.asarray(occupied, bool)] = 3
    return img


def topdown_predictions(path: Path, house: np.ndarray, origin_xz, cell_m: float, trajectory_xz: np.ndarray,
                        goals: pd.DataFrame, predictions: pd.DataFrame, dpi: int = 110, rooms: list | None = None) -> Path:
    """One panel per modality: house map (codes of :func:`house_image`), room outlines (``rooms``: dicts with
    ``rect_xz`` [x0, z0, x1, z1] and ``name``), trajectory (x, z), ground truth (stars) and each method's
    top-5 predictions (one marker per method, one colour per goal)."""
    plt = _plt()
    gz, gx = house.shape
    extent = (origin_xz[0] - cell_m / 2, origin_xz[0] + (gx - 0.5) * cell_m,
              origin_xz[1] + (gz - 0.5) * cell_m, origin_xz[1] - cell_m / 2)     # z grows downward in the image
    methods = list(dict.fromkeys(predictions["method"]))
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5))
    colours = plt.get_cmap("tab10")
    for ax, mod in zip(axes, MODALITIES):
        ax.imshow(house, cmap="Greys", vmin=0, vmax=4, extent=extent, interpolation="nearest")
        for r in rooms or []:
            x0, z0, x1, z1 = r["rect_xz"]
            ax.add_patch(plt.Rectangle((x0, z0), x1 - x0, z1 - z0, fill=False, ec="tab:brown", lw=1))
            ax.text(x0 + 0.1, z0 + 0.3, str(r.get("name", "")), fontsize=6, color="tab:brown")
        if len(trajectory_xz):
            ax.plot(trajectory_xz[:, 0], trajectory_xz[:, 1], "-", color="tab:cyan", lw=0.8, alpha=0.7, label="trajectory")
        sub = goals[goals["modality"] == mod]
        for gi, (_, goal) in enumerate(sub.iterrows()):
            c = colours(gi % 10)
            gt = np.asarray([np.asarray(p) for p in goal["positions"]]).reshape(-1, 3)
            ax.scatter(gt[:, 0], gt[:, 2], marker="*", s=220, color=c, edgecolor="k", zorder=3, alpha=0.6,
                       label=f"{goal['goal_id']}: {str(goal['query'])[:24]}")
            for mi, m in enumerate(methods):
                p = predictions[(predictions["method"] == m) & (predictions["goal_id"] == goal["goal_id"])]
                if len(p):
                    mk = METHOD_MARKERS.get(m, "os^Dv"[mi % 5] if m != methods[0] else "o")
                    ax.scatter(p["x"], p["z"], marker=mk, s=np.where(p["rank"] == 1, 80, 30), facecolor="none",
                               edgecolor=c, linewidth=1.8, zorder=6)
        ax.set_title(f"{mod} goals")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.legend(fontsize=6, loc="upper right")
    handles = [plt.Line2D([], [], marker=METHOD_MARKERS.get(m, "o" if i == 0 else "os^Dv"[i % 5]), ls="",
                          mfc="none", mec="k", label=m) for i, m in enumerate(methods)]
    fig.legend(handles=handles, loc="lower center", ncol=max(len(handles), 1))
    fig.suptitle("Ground truth (stars) and top-5 predictions (large marker = rank 1)")
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def success_bars(path: Path, scores: pd.DataFrame, dpi: int = 110) -> Path:
    """Grouped bars: top-5 success (%) per modality (object, text, image, average) and method."""
    plt = _plt()
    methods = list(dict.fromkeys(scores["method"]))
    cols = (*MODALITIES, "average")
    x = np.arange(len(cols))
    w = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, m in enumerate(methods):
        s = scores[scores["method"] == m].set_index("modality")
        vals = [100 * float(s.loc[c, "success"]) if c in s.index and np.isfinite(s.loc[c, "success"]) else 0.0 for c in cols]
        ax.bar(x + (i - (len(methods) - 1) / 2) * w, vals, w, label=m)
    ax.set_xticks(x, cols)
    ax.set_ylim(0, 100)
    ax.set_ylabel("top-5 success (%)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)
