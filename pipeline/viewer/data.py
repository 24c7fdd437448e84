"""What the viewer reads: the cached artifacts of the scene's current config keys (nothing is computed).

Keys are resolved exactly as ``python -m pipeline status`` resolves them
(:func:`pipeline.runner.compute_keys` on the ``localize`` target); a stage whose
artifact is not in the store is a :class:`~pipeline.errors.UserError` naming the
command that makes it.
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from pipeline.errors import UserError

#: the stages the viewer reads (their upstream closure is the localize target's)
NEEDED = ("explore", "goals", "perceive", "reconstruct", "memory", "vlmaps", "localize")


def make_command(cfg, overrides: list[str] | None = None) -> str:
    """The command that builds the viewer's artifacts for this config (``make localize SCENE=...``)."""
    extra = [o for o in (overrides or []) if not o.startswith(("scene=", "view.", "command=", "stage="))]
    args = f" ARGS={shlex.quote(' '.join(extra))}" if extra else ""
    return f"make localize SCENE={cfg.scene.name}{args}"


def resolve_artifacts(cfg, overrides: list[str] | None = None) -> dict:
    """{stage: Artifact} for every stage in :data:`NEEDED`, at the keys of the current config."""
    from pipeline.runner import compute_keys, load_registry, store_for

    scene = str(cfg.scene.name)
    if scene == "all":
        raise UserError("scene=all: the viewer shows one scene; pass scene=<name> (e.g. scene=demo)")
    store = store_for(cfg)
    if not store.root.is_dir():
        raise UserError(f"no artifact store at {store.root}; build the artifacts with `{make_command(cfg, overrides)}`")
    keys = compute_keys(load_registry(), cfg, "localize")
    arts, missing = {}, []
    for n in NEEDED:
        art = store.get(scene, n, keys[n])
        if art is None:
            missing.append(f"{n} {keys[n]}")
        arts[n] = art
    if missing:
        raise UserError(f"scene {scene}: no cached artifact for {', '.join(missing)} under {store.root}; "
                        f"make them with `{make_command(cfg, overrides)}`")
    return arts


def _entry_centres(cfg, memory, entries: np.ndarray, entry: np.ndarray) -> np.ndarray:
    """[E, 3] world location of each codebook row ``entries`` under the query rule ``localize.lagmemo``
    (memory v4 stores no location: it is computed at query time, as localize does)."""
    import torch

    from pipeline.memory.query import entry_locations, query_config

    q = query_config(cfg.localize.get("lagmemo") if "localize" in cfg else None)
    fz = memory.zarr("features")
    n_e = int(max(entries.max(initial=-1), entry.max(initial=-1))) + 1
    loc = entry_locations(torch.from_numpy(entry), torch.from_numpy(np.asarray(fz["means"][:], np.float32)),
                          torch.from_numpy(np.asarray(fz["opacity"][:], np.float32)), n_e, float(q.min_opacity),
                          str(q.location), float(q.mode_cell_m))
    return loc[entries]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


@dataclass
class SceneData:
    """Everything the viewer draws, as plain arrays (world frame: Habitat's, y up, metres)."""

    scene: str
    means: np.ndarray          # [N, 3] f32 Gaussian centres
    rgb: np.ndarray            # [N, 3] f32 0..1
    radius: np.ndarray         # [N] f32 isotropic radius, metres
    opacity: np.ndarray        # [N] f32 0..1
    entry: np.ndarray          # [N] int fine codebook entry of each Gaussian (-1: none)
    coarse: np.ndarray         # [N] int coarse cluster of each Gaussian (-1: none)
    c2w: np.ndarray            # [F, 4, 4] f64 OpenCV camera-to-world of every explore frame (NaN: missing)
    keyframes: np.ndarray      # [K] int mapped frames of reconstruct
    intrinsics: dict           # fx, fy, cx, cy, width, height of the explore frames
    house: np.ndarray          # [Gz, Gx] u8 codes 0 unseen, 1 seen, 2 navigable, 3 occupied
    origin_xz: tuple           # world (x, z) of map cell (0, 0), metres
    cell_m: float
    floor_y: float
    entries: pd.DataFrame      # kept codebook rows: entry, coarse, fine, n_gaussians, occupancy, x, y, z
    entry_features: np.ndarray  # [E, D] f32 L2-normalised language features of ``entries``
    goals: pd.DataFrame        # goals.parquet
    predictions: pd.DataFrame  # localize predictions.parquet
    methods: list              # localize's method names, in its order
    top_k: int
    radius_m: float            # success radius (eval.success_radius_m)
    arts: dict = field(repr=False, default_factory=dict)

    @property
    def n(self) -> int:
        return int(len(self.means))


def load_scene(cfg, arts: dict) -> SceneData:
    """Read the arrays the viewer draws from the artifacts ``arts`` (:func:`resolve_artifacts`)."""
    from pipeline.baselines.vlmaps.io import fixed_list_to_numpy, trajectory_c2w
    from pipeline.eval.plots import house_image

    g = arts["reconstruct"].zarr("gaussians")
    means = np.asarray(g["means"][:], np.float32)
    feats = arts["memory"].zarr("features")
    entry = np.asarray(feats["entry"][:]).astype(np.int64)
    coarse = np.asarray(feats["coarse"][:]).astype(np.int64) if "coarse" in feats else np.full(len(entry), -1)
    if len(entry) != len(means):
        raise UserError(f"memory {arts['memory'].path} has {len(entry)} Gaussians but reconstruct has {len(means)}; "
                        f"rebuild with `make localize SCENE={cfg.scene.name}`")
    cb = arts["memory"].arrow("codebook")
    keep = np.asarray(cb.column("keep").to_numpy(zero_copy_only=False), bool) if "keep" in cb.column_names \
        else np.ones(cb.num_rows, bool)
    cent = _entry_centres(cfg, arts["memory"], np.asarray(cb.column("entry").to_numpy()).astype(np.int64), entry)
    keep &= np.isfinite(cent).all(axis=1)
    lang = fixed_list_to_numpy(cb.column("feature"))
    norms = np.linalg.norm(lang, axis=1)
    keep &= norms > 0
    entries = pd.DataFrame({
        "entry": np.asarray(cb.column("entry").to_numpy()).astype(int),
        "coarse": np.asarray(cb.column("coarse").to_numpy()).astype(int),
        "fine": np.asarray(cb.column("fine").to_numpy()).astype(int),
        "n_gaussians": np.asarray(cb.column("n_gaussians").to_numpy()).astype(int),
        "occupancy": np.asarray(cb.column("occupancy").to_numpy()).astype(int),
        "x": cent[:, 0], "y": cent[:, 1], "z": cent[:, 2]})[keep].reset_index(drop=True)
    entry_features = (lang[keep] / norms[keep, None]).astype(np.float32)

    explore = arts["explore"]
    m = explore.zarr("map")
    occ = m["occupied_sensed"] if "occupied_sensed" in m else m["occupied"]
    house = house_image(m["seen"][:] if "seen" in m else None, m["navigable"][:], occ[:])
    metrics = arts["reconstruct"].table("frames_metrics")
    kf = metrics.loc[metrics["kind"] == "mapping", "frame"] if "kind" in metrics else metrics["frame"]
    loc = arts["localize"]
    pred = loc.table("predictions")
    return SceneData(
        scene=str(cfg.scene.name), means=means, rgb=np.clip(np.asarray(g["rgb"][:], np.float32), 0, 1),
        radius=np.exp(np.asarray(g["log_radius"][:], np.float32)),
        opacity=_sigmoid(np.asarray(g["logit_opacity"][:], np.float32)), entry=entry, coarse=coarse,
        c2w=trajectory_c2w(explore), keyframes=np.asarray(kf, int), intrinsics=dict(explore.attrs["intrinsics"]),
        house=house, origin_xz=tuple(float(v) for v in m.attrs["origin_xz"]), cell_m=float(m.attrs["cell_m"]),
        floor_y=float(explore.attrs.get("floor_y", 0.0)), entries=entries, entry_features=entry_features,
        goals=arts["goals"].table("goals"), predictions=pred,
        methods=list(loc.attrs.get("methods", list(dict.fromkeys(pred["method"])))),
        top_k=int(loc.attrs.get("top_k", cfg.localize.top_k)), radius_m=float(cfg.eval.success_radius_m), arts=arts)


def mask_crops(arts: dict, feature: np.ndarray, n: int, size_px: int) -> list[tuple[np.ndarray, str]]:
    """The ``n`` perceive masks whose vision-language feature is closest (cosine) to ``feature`` [D], as
    (RGB crop [size_px, size_px, 3] u8 of the explore frame inside the mask's box, caption).

    The per-entry association (which masks were matched to which entry) is not stored in the
    memory artifact, so these are the best-*matching* masks by feature, not the associated ones."""
    import cv2

    from pipeline.baselines.vlmaps.io import fixed_list_to_numpy

    if n <= 0:
        return []
    tbl = arts["perceive"].arrow("masks")
    if tbl.num_rows == 0:
        return []
    f = fixed_list_to_numpy(tbl.column("feature"))                       # [R, D]
    f = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
    sim = f @ (feature / max(float(np.linalg.norm(feature)), 1e-12))
    order = np.argsort(-sim)[:n]
    frames = np.asarray(tbl.column("frame").to_numpy())
    bbox = np.asarray(tbl.column("bbox").to_pylist(), np.int64).reshape(-1, 4)    # [R, 4] x0, y0, x1, y1
    rgb = arts["explore"].zarr("frames")["rgb"]
    labels = arts["perceive"].zarr("masks")
    out = []
    for r in order:
        img = np.asarray(rgb[int(frames[r])])                              # [H, W, 3]
        x0, y0, x1, y1 = (int(v) for v in bbox[r])
        sx, sy = img.shape[1] / labels["labels"].shape[2], img.shape[0] / labels["labels"].shape[1]
        crop = img[int(y0 * sy):max(int(y1 * sy), int(y0 * sy) + 1), int(x0 * sx):max(int(x1 * sx), int(x0 * sx) + 1)]
        h, w = crop.shape[:2]
        s = size_px / max(h, w)
        crop = cv2.resize(crop, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_NEAREST)
        pad = np.zeros((size_px, size_px, 3), np.uint8)
        pad[:crop.shape[0], :crop.shape[1]] = crop
        out.append((pad, f"frame {int(frames[r])}, cos {float(sim[r]):.2f}"))
    return out
