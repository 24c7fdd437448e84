"""Pictures of navigation runs: top-down maps (trajectory, candidates, scan points, stop, target) and
frame strips re-rendered from the logged poses (imageio)."""

from __future__ import annotations

import numpy as np
import pandas as pd


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def pick_subtasks(per: pd.DataFrame, method: str, n: int) -> pd.DataFrame:
    """The first ``n`` subtasks of ``method`` with at least one step (one per modality first)."""
    p = per[(per["method"] == method) & (per["steps"] > 0)]
    first = p.groupby("modality", sort=False).head(1)
    rest = p.drop(first.index)
    return pd.concat([first, rest]).head(n)


def topdown_runs(out, explore, per: pd.DataFrame, steps: pd.DataFrame, goals: pd.DataFrame, methods: list[str],
                 n: int, gt: dict | None = None) -> list[str]:
    """One PNG per method: its picked subtasks, each a panel (``gt[method]`` True: titled as reading ground
    truth). Returns the file names."""
    from pipeline.eval.plots import house_image
    from pipeline.world.tables import goal_positions

    if n <= 0 or per.empty:
        return []
    plt = _plt()
    m = explore.zarr("map")
    occ = m["occupied_sensed"] if "occupied_sensed" in m else m["occupied"]
    house = house_image(m["seen"][:] if "seen" in m else None, m["navigable"][:], occ[:])
    ox, oz = m.attrs["origin_xz"]
    cell = float(m.attrs["cell_m"])
    gz, gx = house.shape
    extent = (ox - cell / 2, ox + (gx - 0.5) * cell, oz + (gz - 0.5) * cell, oz - cell / 2)
    g = goals.set_index("goal_id")
    names = []
    for meth in methods:
        pick = pick_subtasks(per, meth, n)
        if pick.empty:
            continue
        fig, axes = plt.subplots(1, len(pick), figsize=(5 * len(pick), 5), squeeze=False)
        for ax, (_, r) in zip(axes[0], pick.iterrows()):
            ax.imshow(house, cmap="Greys", vmin=0, vmax=4, extent=extent, interpolation="nearest")
            s = steps[(steps["method"] == meth) & (steps["goal_id"] == r["goal_id"])]
            xs = np.concatenate([[r["start_x"]], s["x"].to_numpy()])
            zs = np.concatenate([[r["start_z"]], s["z"].to_numpy()])
            ax.plot(xs, zs, "-", color="tab:red", lw=1.2, label="trajectory")
            c = np.asarray(list(r["candidates"]) if "candidates" in r and r["candidates"] is not None else [], float).reshape(-1, 3)
            if len(c):
                ax.scatter(c[:, 0], c[:, 2], marker="o", facecolors="none", edgecolors="tab:blue", s=60, label="candidates")
                for k, p in enumerate(c):
                    ax.annotate(str(k + 1), (p[0], p[2]), fontsize=7, color="tab:blue")
            sp = np.asarray(list(r["scan_points"]) if "scan_points" in r and r["scan_points"] is not None else [], float).reshape(-1, 2)
            if len(sp):
                ax.scatter(sp[:, 0], sp[:, 1], marker="x", color="tab:orange", s=40, label="scans")
            t = goal_positions(g.loc[r["goal_id"], "positions"])
            ax.scatter(t[:, 0], t[:, 2], marker="*", color="gold", edgecolors="k", s=160, label="target", zorder=5)
            ax.scatter([r["start_x"]], [r["start_z"]], marker="s", color="tab:green", s=40, label="start", zorder=5)
            ax.scatter([r["stop_x"]], [r["stop_z"]], marker="D", color="tab:purple", s=50, label="stop", zorder=6)
            ok = "success" if bool(r["success"]) else (r["failure"] or "miss")
            if "stopped" in r and not bool(r["stopped"]):
                ok += ", no STOP (step limit)"
            ax.set_title(f"{r['goal_id']} {r['modality']}: {ok}\n{r['steps']} steps, SPL {100 * r['spl']:.0f}", fontsize=9)
            ax.set_xticks([]), ax.set_yticks([])
        axes[0][0].legend(fontsize=7, loc="lower left")
        fig.suptitle(meth + (" (reads ground truth: a ceiling)" if (gt or {}).get(meth) else ""), fontsize=10)
        name = f"topdown_{meth}.png"
        fig.tight_layout()
        fig.savefig(out.file(name), dpi=90)
        plt.close(fig)
        names.append(name)
    return names


def frame_strip(out, sim, per: pd.DataFrame, steps: pd.DataFrame, methods: list[str], n_frames: int = 8) -> list[str]:
    """One PNG per method: ``n_frames`` frames of its first picked subtask, re-rendered from the logged poses."""
    import imageio.v3 as iio

    names = []
    for meth in methods:
        pick = pick_subtasks(per, meth, 1)
        if pick.empty:
            continue
        r = pick.iloc[0]
        s = steps[(steps["method"] == meth) & (steps["goal_id"] == r["goal_id"])]
        if s.empty:
            continue
        idx = np.unique(np.linspace(0, len(s) - 1, min(n_frames, len(s))).round().astype(int))
        frames = []
        for i in idx:
            row = s.iloc[i]
            sim.reset(float(row["x"]), float(row["z"]), float(row["yaw"]))
            frames.append(sim.observe().rgb)
        strip = np.concatenate([np.pad(f, ((2, 2), (2, 2), (0, 0)), constant_values=255) for f in frames], axis=1)
        name = f"frames_{meth}.png"
        iio.imwrite(out.file(name), strip)
        names.append(name)
    return names
