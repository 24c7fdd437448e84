"""``encoder=tinyvlm``: the offline learned vision-language model (pixels in, MiniLM space out).

Text tower: the frozen all-MiniLM-L6-v2 (:class:`~pipeline.perception.text.MiniLMTextEncoder`),
so any text (GOAT-Core queries, user text) is encoded unchanged. Image tower
(:class:`ImageTower`): a small CNN trained contrastively against that frozen text space
(locked-text, LiT-style) on renders of TRAIN-split houses (``pipeline.perception.train_tinyvlm``).

Input of one mask (the same for training and inference, :func:`prepare_masks`):

* the open_clip backend's masked crop (:func:`pipeline.perception.clip.masked_crop`: bbox +
  margin, outside black, padded square) of the RGB frame and of the mask itself, at
  ``crop_size`` pixels -> [4, S, S] (RGB, mask) in 0..1;
* optionally (``context`` > 0, a property of the weights file) a context crop (:func:`context_crop`):
  the square around the bbox grown ``context`` times, unmasked, with the mask as its fourth
  channel, so the tower also sees what surrounds the object -> [8, S, S];
* 9 geometry numbers (:func:`geometry_features`): bbox centre (x, y) and log size (w, h) as
  image fractions, fill (area / bbox area), log median depth (m) of the mask and a valid-depth
  flag, log metric width and height (image fraction x depth, a proxy proportional to metres
  for a fixed field of view).

An image goal is the whole image as one mask (open_clip: the whole image padded square), from
its RGB alone: GOAT-Core goal pictures carry no depth, so :meth:`TinyVLMEncoder.encode_image`
never reads one. Its geometry numbers are then the documented RGB-only substitute: the four
box numbers and fill of the whole image (0, 0, 0, 0, 1) and neutral depth numbers (log depth 0,
valid-depth flag 0, metric sizes 0), the values a mask without valid depth gets. Training renders
its goal-view samples the same way (``train_tinyvlm.render_samples``), so the tower sees image
goals in training as it sees them at query time. Nothing here reads an instance buffer: ``instance`` arguments exist only for the common
encoder interface and are ignored.
"""

from __future__ import annotations

import hashlib
import threading
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from pipeline.errors import UserError
from pipeline.perception.clip import masked_crop
from pipeline.perception.config import TinyVLMConfig
from pipeline.perception.masks import mask_stats
from pipeline.perception.text import MiniLMTextEncoder

N_GEOM = 9
_MODELS: dict[tuple, "ImageTower"] = {}
_LOCK = threading.Lock()


class ImageTower(nn.Module):
    """[B, C, S, S] crops (C = 4, or 8 with a context crop) + [B, 9] geometry -> [B, 384] L2-normalised embeddings.

    Four stages of (3x3 conv, BatchNorm, ReLU) with width w, 2w, 4w, 4w, max-pooling between
    them, global average pooling, concatenation with an MLP of the geometry numbers, and a
    two-layer projection head into the text space.
    """

    def __init__(self, width: int = 48, dim: int = 384, geom: int = N_GEOM, in_ch: int = 4):
        super().__init__()
        w = [width, 2 * width, 4 * width, 4 * width]
        layers, cin = [], int(in_ch)
        for i, c in enumerate(w):
            layers += [nn.Conv2d(cin, c, 3, padding=1, bias=False), nn.BatchNorm2d(c), nn.ReLU(inplace=True)]
            if i < len(w) - 1:
                layers.append(nn.MaxPool2d(2))
            cin = c
        layers += [nn.AdaptiveAvgPool2d(1), nn.Flatten()]
        self.cnn = nn.Sequential(*layers)
        self.geom = nn.Sequential(nn.Linear(geom, 64), nn.ReLU(inplace=True))
        self.head = nn.Sequential(nn.Linear(w[-1] + 64, 512), nn.ReLU(inplace=True), nn.Linear(512, dim))
        self.width, self.dim, self.in_ch = width, dim, int(in_ch)

    def forward(self, crops: torch.Tensor, geom: torch.Tensor) -> torch.Tensor:
        h = torch.cat([self.cnn(crops), self.geom(geom)], dim=1)
        return nn.functional.normalize(self.head(h), dim=-1)


def catalogue() -> list[str]:
    """The offline zero-shot vocabulary: every world catalogue category plus wall, floor, ceiling
    (the world's vocabulary, not the contents of any house)."""
    from pipeline.world.catalogue import CATEGORIES, STRUCTURE

    return sorted(set(CATEGORIES) | set(STRUCTURE))


def geometry_features(labels: np.ndarray, depth: np.ndarray | None, area: np.ndarray,
                      bbox: np.ndarray) -> np.ndarray:
    """[M, 9] float32 geometry numbers of masks 0..M-1 (see the module doc); depth in metres, 0 = invalid."""
    H, W = labels.shape
    M = len(area)
    x0, y0, x1, y1 = (bbox[:, i].astype(np.float64) for i in range(4))
    wf, hf = np.maximum(x1 - x0, 1) / W, np.maximum(y1 - y0, 1) / H
    fill = area / np.maximum((x1 - x0) * (y1 - y0), 1)
    med = np.zeros(M)
    if depth is not None and M:
        ok = (labels >= 0) & (depth > 0)
        lab, d = labels[ok].astype(np.int64), depth[ok].astype(np.float64)
        order = np.lexsort((d, lab))                 # per-mask median of valid depth
        lab, d = lab[order], d[order]
        start = np.searchsorted(lab, np.arange(M))
        cnt = np.bincount(lab, minlength=M)[:M]
        has = cnt > 0
        med[has] = d[start[has] + cnt[has] // 2]
    has = med > 0
    ld = np.where(has, np.log(np.maximum(med, 1e-3)), 0.0)
    g = np.stack([(x0 + x1) / (2 * W) - 0.5, (y0 + y1) / (2 * H) - 0.5, np.log(wf), np.log(hf), fill,
                  ld, has.astype(np.float64), np.where(has, np.log(wf) + ld, 0.0), np.where(has, np.log(hf) + ld, 0.0)], 1)
    return g.astype(np.float32).reshape(M, N_GEOM)


def context_crop(rgb: np.ndarray, mask: np.ndarray, bbox: np.ndarray, size: int, grow: float) -> np.ndarray:
    """[size, size, 4] uint8: the square of side ``grow`` x the bbox's longer side around the bbox centre,
    unmasked (outside the image black), with the mask x 255 as the fourth channel."""
    H, W = mask.shape
    x0, y0, x1, y1 = (float(v) for v in bbox)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    half = max(x1 - x0, y1 - y0, 1.0) * float(grow) / 2
    a0, b0 = int(np.floor(cx - half)), int(np.floor(cy - half))
    s = max(int(np.ceil(2 * half)), 1)
    sq = np.zeros((s, s, 4), np.uint8)
    ix0, iy0, ix1, iy1 = max(a0, 0), max(b0, 0), min(a0 + s, W), min(b0 + s, H)
    if ix1 > ix0 and iy1 > iy0:
        sq[iy0 - b0:iy1 - b0, ix0 - a0:ix1 - a0, :3] = rgb[iy0:iy1, ix0:ix1]
        sq[iy0 - b0:iy1 - b0, ix0 - a0:ix1 - a0, 3] = mask[iy0:iy1, ix0:ix1] * np.uint8(255)
    interp = cv2.INTER_AREA if s > size else cv2.INTER_CUBIC
    return cv2.resize(sq, (size, size), interpolation=interp)


def prepare_masks(rgb: np.ndarray, labels: np.ndarray, depth: np.ndarray | None, size: int,
                  margin: float, context: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(crops [M, S, S, C] uint8 (RGB + mask x 255; C = 8 with the context crop's four channels after them
    when ``context`` > 0), geometry [M, 9] float32) of labels 0..M-1."""
    area, bbox = mask_stats(labels)
    M = len(area)
    crops = np.zeros((M, size, size, 8 if context > 0 else 4), np.uint8)
    for m in range(M):
        if area[m] > 0:
            mk = labels == m
            crops[m, :, :, :3] = masked_crop(rgb, mk, bbox[m], size, margin)
            crops[m, :, :, 3] = masked_crop(np.repeat(mk[:, :, None] * np.uint8(255), 3, 2), mk, bbox[m],
                                            size, margin)[:, :, 0]
            if context > 0:
                crops[m, :, :, 4:] = context_crop(rgb, mk, bbox[m], size, context)
    return crops, geometry_features(labels, depth, area.astype(np.float64), bbox)


def prepare_image(rgb: np.ndarray, depth: np.ndarray | None, size: int,
                  context: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The whole image as one mask (as open_clip's encode_image): (crop [1, S, S, C], geometry [1, 9])."""
    H, W = rgb.shape[:2]
    return prepare_masks(rgb, np.zeros((H, W), np.int16), depth, size, 0.0, context)


def to_tensors(crops: np.ndarray, geom: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """uint8 [B, S, S, C], float [B, 9] -> float tensors [B, C, S, S] in 0..1 and [B, 9]."""
    x = torch.from_numpy(np.ascontiguousarray(crops)).permute(0, 3, 1, 2).float() / 255.0
    return x, torch.from_numpy(np.ascontiguousarray(geom, np.float32))


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_tower(model: ImageTower, path: str | Path, meta: dict) -> str:
    """Write float16 weights + architecture/crop metadata; returns the file's sha256."""
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": state, "width": model.width, "dim": model.dim, "in_ch": model.in_ch, **meta}, str(path))
    return file_sha256(path)


def load_tower(path: str | Path, expect_sha256: str = "") -> tuple[ImageTower, dict]:
    """(model in eval mode, float32; metadata) from a file written by :func:`save_tower`."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"tinyvlm weights {p} not found (perception.tinyvlm.weights); they ship in the "
                        "repository: restore the file with git, or retrain with `make train-sensor`")
    sha = file_sha256(p)
    if expect_sha256 and sha != expect_sha256:
        raise UserError(f"tinyvlm weights {p} have sha256 {sha[:16]}..., the config expects "
                        f"{expect_sha256[:16]}... (perception.tinyvlm.weights_sha256); set it to the new file's "
                        "sha256 after retraining (docs/perception.md, model card)")
    key = (str(p.resolve()), sha)
    with _LOCK:
        if key not in _MODELS:
            blob = torch.load(str(p), map_location="cpu", weights_only=True)
            net = ImageTower(int(blob["width"]), int(blob["dim"]), in_ch=int(blob.get("in_ch", 4)))
            net.load_state_dict({k: (v.float() if v.is_floating_point() else v) for k, v in blob["state_dict"].items()})
            net.eval()
            meta = {k: v for k, v in blob.items() if k != "state_dict"}
            _MODELS[key] = (net, meta)
        return _MODELS[key]


def embed(model: ImageTower, crops: np.ndarray, geom: np.ndarray, batch_size: int = 256,
          single_thread_crops: int = 512) -> np.ndarray:
    """[B, 384] float32 L2-normalised embeddings of prepared crops (eval mode, no grad).

    Up to ``single_thread_crops`` crops (a frame's masks) run on one thread: on busy shared cores
    extra intra-op threads mostly wait for each other (measured on the demo house under load
    ~18: 347 masks/s on one thread, 22 on two), as for the text encoder.
    """
    out = []
    threads = torch.get_num_threads()
    one = len(crops) <= single_thread_crops and threads > 1
    if one:
        torch.set_num_threads(1)
    try:
        with torch.no_grad():
            for i in range(0, len(crops), batch_size):
                x, g = to_tensors(crops[i:i + batch_size], geom[i:i + batch_size])
                out.append(model(x, g).numpy())
    finally:
        if one:
            torch.set_num_threads(threads)
    return np.concatenate(out).astype(np.float32) if out else np.zeros((0, model.dim), np.float32)


class TinyVLMEncoder:
    """Mask / image features from pixels (+ depth) and text features from MiniLM; see the module doc."""

    reads_instance_buffer = False

    def __init__(self, cfg: TinyVLMConfig):
        from pipeline.config import resolve_path

        self.cfg = cfg
        self.model, meta = load_tower(resolve_path(cfg.weights), cfg.weights_sha256)
        self.size, self.margin = int(meta["crop_size"]), float(meta["crop_margin"])
        self.context = float(meta.get("context", 0.0))
        self.text = MiniLMTextEncoder()
        self.dim = self.text.dim
        self.name = f"tinyvlm:{Path(cfg.weights).stem}"

    def encode_text(self, texts: list[str]) -> np.ndarray:
        """[N, 384] float32, L2-normalised (the frozen text tower)."""
        return self.text.encode_text(texts)

    def encode_masks(self, rgb: np.ndarray, labels: np.ndarray, instance=None, depth=None) -> np.ndarray:
        """[M, 384] float32 L2-normalised; row m = label m of ``labels`` [H, W]. ``instance`` is ignored."""
        rgb, labels = np.asarray(rgb), np.asarray(labels)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != labels.shape:
            raise UserError(f"tinyvlm: rgb {rgb.shape} and labels {labels.shape} do not match")
        d = None if depth is None else np.asarray(depth, np.float32)
        crops, geom = prepare_masks(rgb.astype(np.uint8), labels, d, self.size, self.margin, self.context)
        return embed(self.model, crops, geom, self.cfg.batch_size)

    def encode_image(self, rgb: np.ndarray, instance=None, depth=None) -> np.ndarray:
        """[384] float32: the whole goal image from its RGB alone (``instance`` and ``depth`` exist for the
        common interface and are ignored: the geometry numbers are the RGB-only substitute, module doc)."""
        rgb = np.asarray(rgb, np.uint8)
        crops, geom = prepare_image(rgb, None, self.size, self.context)
        return embed(self.model, crops, geom)[0]
