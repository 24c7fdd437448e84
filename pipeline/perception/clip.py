"""``encoder=open_clip``: real CLIP features of masked crops (paper setup ViT-B-16 / laion2b_s34b_b88k).

Per mask: the mask's bounding box (plus ``crop_margin`` of its side) is cut
from the frame with every pixel outside the mask set to black, padded to a
square with black (centred), resized to the model's input size and normalised
with the model's mean / std; crops go through the image tower in batches of
``batch_size`` (fp16 on CUDA); outputs are L2-normalised. Text goes through
the same model's text tower. Image goals: the whole image, padded square.

Weights are only ever read from disk: ``checkpoint`` (a local file) or the
``pretrained`` tag looked up in the local open_clip / Hugging Face cache. When
they are missing, construction raises a UserError naming the file and how to
get it; there is no fallback to random weights (tests build random weights on
purpose through ``OpenClipEncoder(..., random_weights=True)``, which no config
can reach).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.errors import UserError
from pipeline.perception.config import OpenClipConfig
from pipeline.perception.masks import mask_stats

_MODELS: dict[tuple, tuple] = {}
_LOCK = threading.Lock()


def find_pretrained(model: str, tag: str, cache_dir: str = "") -> tuple[str, dict]:
    """Local weights file of open_clip ``model``/``tag`` -> (path, pretrained cfg); UserError if absent.

    Never downloads: Hugging Face entries are looked up with ``try_to_load_from_cache``,
    URL entries in the open_clip cache folder.
    """
    import open_clip
    from open_clip import pretrained as ocp

    if model not in open_clip.list_models():
        raise UserError(f"open_clip has no model {model!r} (perception.open_clip.model); "
                        "see open_clip.list_models()")
    tags = open_clip.list_pretrained_tags_by_model(model)
    if tag not in tags:
        raise UserError(f"open_clip model {model} has no pretrained tag {tag!r} (perception.open_clip.pretrained); "
                        f"known tags: {', '.join(tags)}")
    pcfg = ocp.get_pretrained_cfg(model, tag)
    how = (f"on a machine with internet run `python -c \"import open_clip; open_clip.create_model_and_transforms("
           f"'{model}', pretrained='{tag}')\"` and copy its cache (~/.cache/huggingface/hub or ~/.cache/clip) here, "
           "or set perception.open_clip.checkpoint=/path/to/weights")
    hub = pcfg.get("hf_hub", "")
    looked = []
    if hub:
        from huggingface_hub import try_to_load_from_cache

        if hub.endswith("/"):        # model id only: open_clip's default file names
            repo, names = hub.rstrip("/"), ["open_clip_model.safetensors", "open_clip_pytorch_model.bin"]
        else:
            repo, fn = os.path.split(hub)
            names = [fn]
        for fn in names:
            p = try_to_load_from_cache(repo, fn, cache_dir=cache_dir or None)
            looked.append(f"{repo}/{fn}")
            if isinstance(p, str) and os.path.isfile(p):
                return p, pcfg
    url = pcfg.get("url", "")
    if url:
        folder = Path(cache_dir) if cache_dir else Path(os.path.expanduser("~/.cache/clip"))
        p = folder / os.path.basename(url)
        looked.append(str(p))
        if p.is_file():
            return str(p), pcfg
    raise UserError(f"open_clip weights {model}/{tag} not found locally (looked for {'; '.join(looked)}); {how}")


def _load_model(model: str, weights: str | None, pcfg: dict, device: str, fp16: bool):
    import open_clip

    key = (model, weights, device, fp16)
    with _LOCK:
        if key not in _MODELS:
            kw = {}
            if pcfg.get("mean") is not None:
                kw = {"image_mean": pcfg["mean"], "image_std": pcfg["std"]}
            try:
                net = open_clip.create_model(model, pretrained=weights, device=device, **kw)
            except Exception as e:
                raise UserError(f"open_clip could not load {model} weights from {weights} ({type(e).__name__}: "
                                f"{e}); check that the file matches the model (perception.open_clip.model)") from None
            net.eval()
            if fp16:
                net = net.half()
            tok = open_clip.get_tokenizer(model)
            _MODELS[key] = (net, tok)
        return _MODELS[key]


def masked_crop(rgb: np.ndarray, mask: np.ndarray, bbox: np.ndarray, size: int, margin: float) -> np.ndarray:
    """[size, size, 3] uint8: the mask's bbox (+ margin x its side) with non-mask pixels black, padded
    square (centred, black) and resized."""
    H, W = mask.shape
    x0, y0, x1, y1 = (int(v) for v in bbox)
    mx, my = int(round(margin * (x1 - x0))), int(round(margin * (y1 - y0)))
    x0, y0, x1, y1 = max(0, x0 - mx), max(0, y0 - my), min(W, x1 + mx), min(H, y1 + my)
    crop = np.where(mask[y0:y1, x0:x1, None], rgb[y0:y1, x0:x1], 0).astype(np.uint8)
    h, w = crop.shape[:2]
    s = max(h, w)
    sq = np.zeros((s, s, 3), np.uint8)
    oy, ox = (s - h) // 2, (s - w) // 2
    sq[oy:oy + h, ox:ox + w] = crop
    interp = cv2.INTER_AREA if s > size else cv2.INTER_CUBIC
    return cv2.resize(sq, (size, size), interpolation=interp)


def locate_weights(cfg: OpenClipConfig) -> tuple[str, dict, str]:
    """(weights file, pretrained cfg, tag) of the configured model; UserError naming what is missing."""
    if cfg.checkpoint:
        weights, tag = str(Path(cfg.checkpoint).expanduser()), Path(cfg.checkpoint).name
        if not os.path.isfile(weights):
            raise UserError(f"open_clip checkpoint {weights} does not exist (perception.open_clip.checkpoint); "
                            "point it at a local weights file of the model perception.open_clip.model")
        pcfg = {}
        if cfg.pretrained:
            try:
                from open_clip import pretrained as ocp
                pcfg = ocp.get_pretrained_cfg(cfg.model, cfg.pretrained) or {}
            except Exception:
                pcfg = {}
        return weights, pcfg, tag
    if not cfg.pretrained:
        raise UserError("encoder=open_clip needs perception.open_clip.pretrained (a tag) or "
                        "perception.open_clip.checkpoint (a local file)")
    weights, pcfg = find_pretrained(cfg.model, cfg.pretrained, cfg.cache_dir)
    return weights, pcfg, cfg.pretrained


class OpenClipEncoder:
    """CLIP mask / image / text features. ``random_weights=True`` is for tests only."""

    reads_instance_buffer = False

    def __init__(self, cfg: OpenClipConfig, device: str = "cpu", random_weights: bool = False):
        self.cfg = cfg
        self.device = device
        fp16 = bool(cfg.fp16_on_cuda and str(device).startswith("cuda"))
        if random_weights:
            import open_clip

            weights, pcfg, tag = None, {}, "random"
            if cfg.model not in open_clip.list_models():
                raise UserError(f"open_clip has no model {cfg.model!r}")
        else:
            weights, pcfg, tag = locate_weights(cfg)
        self.model, self.tokenizer = _load_model(cfg.model, weights, pcfg, device, fp16)
        self.dtype = torch.float16 if fp16 else torch.float32
        v = self.model.visual
        size = v.image_size if hasattr(v, "image_size") else 224
        self.size = int(size[0] if isinstance(size, (tuple, list)) else size)
        mean = getattr(v, "image_mean", None) or pcfg.get("mean") or (0.48145466, 0.4578275, 0.40821073)
        std = getattr(v, "image_std", None) or pcfg.get("std") or (0.26862954, 0.26130258, 0.27577711)
        self.mean = torch.tensor(mean, dtype=torch.float32).view(1, 3, 1, 1)
        self.std = torch.tensor(std, dtype=torch.float32).view(1, 3, 1, 1)
        self.name = f"open_clip:{cfg.model}/{tag}"
        with torch.no_grad():
            self.dim = int(self._text_forward(["a"]).shape[1])
        self._cache: dict[str, np.ndarray] = {}

    # ----------------------------------------------------------------------------------- text
    def _text_forward(self, texts: list[str]) -> np.ndarray:
        tok = self.tokenizer(texts).to(self.device)
        with torch.no_grad():
            e = self.model.encode_text(tok).float()
        return torch.nn.functional.normalize(e, dim=-1).cpu().numpy().astype(np.float32)

    def encode_text(self, texts: list[str]) -> np.ndarray:
        """[N, D] float32, L2-normalised."""
        if isinstance(texts, str):
            raise UserError("encode_text takes a list of strings, got one string; wrap it in a list")
        todo = sorted({t for t in texts if t not in self._cache})
        for i in range(0, len(todo), self.cfg.batch_size):
            chunk = todo[i:i + self.cfg.batch_size]
            for t, e in zip(chunk, self._text_forward(chunk)):
                self._cache[t] = e
        if not texts:
            return np.zeros((0, self.dim), np.float32)
        return np.stack([self._cache[t] for t in texts])

    # ---------------------------------------------------------------------------------- image
    def encode_crops(self, crops: np.ndarray) -> np.ndarray:
        """crops [B, S, S, 3] uint8 -> [B, D] float32 L2-normalised (batched by ``batch_size``)."""
        out = []
        for i in range(0, len(crops), self.cfg.batch_size):
            x = torch.from_numpy(np.ascontiguousarray(crops[i:i + self.cfg.batch_size])).permute(0, 3, 1, 2)
            x = (x.float() / 255.0 - self.mean) / self.std
            with torch.no_grad():
                e = self.model.encode_image(x.to(self.device, self.dtype)).float()
            out.append(torch.nn.functional.normalize(e, dim=-1).cpu().numpy())
        if not out:
            return np.zeros((0, self.dim), np.float32)
        return np.concatenate(out).astype(np.float32)

    def mask_crops(self, rgb: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """[M, S, S, 3] uint8 crops of every label 0..M-1 (empty labels give black crops)."""
        area, bbox = mask_stats(labels)
        crops = np.zeros((len(area), self.size, self.size, 3), np.uint8)
        for m in range(len(area)):
            if area[m] > 0:
                crops[m] = masked_crop(rgb, labels == m, bbox[m], self.size, self.cfg.crop_margin)
        return crops

    def encode_masks(self, rgb: np.ndarray, labels: np.ndarray, instance=None, depth=None) -> np.ndarray:
        """[M, D] float32 L2-normalised; row m = label m. ``instance`` and ``depth`` are ignored."""
        rgb = np.asarray(rgb)
        labels = np.asarray(labels)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[:2] != labels.shape:
            raise UserError(f"open_clip: rgb {rgb.shape} and labels {labels.shape} do not match")
        return self.encode_crops(self.mask_crops(rgb.astype(np.uint8), labels))

    def encode_image(self, rgb: np.ndarray, instance=None, depth=None) -> np.ndarray:
        """[D] float32: the whole image padded square."""
        rgb = np.asarray(rgb, np.uint8)
        H, W = rgb.shape[:2]
        crop = masked_crop(rgb, np.ones((H, W), bool), np.array([0, 0, W, H]), self.size, 0.0)
        return self.encode_crops(crop[None])[0]
