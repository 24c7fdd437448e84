"""``encoder=sim_vlm``: a simulated vision-language sensor in the all-MiniLM-L6-v2 text space.

Why: no CLIP weights can be downloaded here, yet everything downstream of
perception must see features that behave like CLIP features of masks: text
queries land near the right objects, instances of one category are similar but
not identical, small / far / truncated masks are noisier, and sometimes an
object is mistaken for a similar category. The sensor card with measured
numbers is ``docs/perception.md``; the parameters are :class:`SimVLMConfig`.

Model (all vectors unit length, D = 384):

* instance embedding e_i = normalise(t("{attributes} {category}") + instance_jitter * u_i),
  u_i a fixed Gaussian direction per (seed, instance id) with E|u_i| = 1;
* mask feature: w_i = pixels of instance i under the mask / mask pixels with an
  instance; mix = normalise(sum_i w_i e_i); with probability ``confusion_prob``
  the dominant instance's embedding is replaced by the same text with one of
  the ``confusion_top_k`` most similar categories; feature = normalise(mix + sigma * n), n ~ N(0, I / D), sigma from
  the mask's area fraction, mean depth and truncation (see the config);
* image goal: the same, with the whole image as the mask, instances weighted by
  a Gaussian centre prior and structure (walls, floor, ceiling) down-weighted;
* text: t(query) straight from the text encoder.

Random draws are seeded by ``perception.seed`` and the frame content.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import UserError
from pipeline.perception.config import SimVLMConfig
from pipeline.perception.masks import border_fraction, frame_rng, mean_depth
from pipeline.perception.text import MiniLMTextEncoder


def _normalise(x: np.ndarray, axis: int = -1) -> np.ndarray:
    n = np.linalg.norm(x, axis=axis, keepdims=True)
    return x / np.maximum(n, 1e-12)


class SimVLMEncoder:
    """The simulated sensor. ``instances``: the explore instances table (needed for masks and images)."""

    name = "sim_vlm"
    reads_instance_buffer = True     # ground-truth-fed: an ablation option only

    def __init__(self, cfg: SimVLMConfig, instances=None, seed: int = 0):
        self.cfg = cfg
        self.seed = int(seed)
        self.text = MiniLMTextEncoder()
        self.dim = self.text.dim
        self._inst = None
        if instances is not None:
            self._setup_instances(instances)

    # ----------------------------------------------------------------------------------- text
    def encode_text(self, texts: list[str]) -> np.ndarray:
        """[N, 384] float32, L2-normalised."""
        return self.text.encode_text(texts)

    # ------------------------------------------------------------------------------ instances
    def _setup_instances(self, instances) -> None:
        cols = set(instances.columns)
        for need in ("instance_id", "category"):
            if need not in cols:
                raise UserError(f"sim_vlm: instances table lacks column '{need}' (has {sorted(cols)}); "
                                "re-run the explore stage")
        c = self.cfg
        ids = np.asarray(instances["instance_id"], np.int64)
        if len(np.unique(ids)) != len(ids):
            raise UserError("sim_vlm: instances table has duplicate instance_id values; re-run the explore stage")
        cats = [str(x) for x in instances["category"]]
        attrs = [("" if (a is None or (isinstance(a, float) and np.isnan(a))) else str(a))
                 for a in (instances["attributes"] if "attributes" in cols else [""] * len(ids))]
        structure = (np.asarray(instances["is_structure"], bool) if "is_structure" in cols
                     else np.zeros(len(ids), bool))
        self.catalogue = sorted(set(cats) | set(c.catalogue))
        cat_emb = self.text.encode_text(self.catalogue)                                 # [C, D]
        sim = cat_emb @ cat_emb.T
        np.fill_diagonal(sim, -np.inf)
        k = min(max(1, c.confusion_top_k), len(self.catalogue) - 1)
        if k >= 1:
            top = np.argsort(-sim, axis=1, kind="stable")[:, :k]                            # [C, k]
            logits = np.take_along_axis(sim, top, 1) / max(c.confusion_temperature, 1e-6)
            logits -= logits.max(1, keepdims=True)
            p = np.exp(logits)
            self._confusion_top, self._confusion_p = top, p / p.sum(1, keepdims=True)    # [C, k]
        else:                                    # a one-category catalogue cannot be confused
            self._confusion_top = np.zeros((len(self.catalogue), 0), np.int64)
            self._confusion_p = np.zeros((len(self.catalogue), 0))
        cat_index = {k: i for i, k in enumerate(self.catalogue)}
        self._cat_of = np.array([cat_index[k] for k in cats], np.int64)
        self._attrs = attrs
        texts = [self._inst_text(a, k) for a, k in zip(attrs, cats)]
        base = self.text.encode_text(texts)                                              # [K, D]
        if len(self.catalogue) > 1 and c.confusion_prob > 0:     # every confusion text, in one batched call
            self.text.encode_text([self._inst_text(a, self.catalogue[o]) for a, k in zip(attrs, cats)
                                   for o in self._confusion_top[self.catalogue.index(k)]])
        jit = np.stack([np.random.default_rng([self.seed & 0xFFFFFFFF, 7919, int(i) & 0xFFFFFFFF])
                        .standard_normal(self.dim) for i in ids]) / np.sqrt(self.dim) if len(ids) else base * 0
        self._emb = _normalise(base + c.instance_jitter * jit).astype(np.float32)        # [K, D]
        self._jit = jit
        self._ids = ids
        self._structure = structure
        order = np.argsort(ids)
        self._sorted_ids, self._sorted_rows = ids[order], order
        self._inst = True

    def _inst_text(self, attributes: str, category: str) -> str:
        return " ".join(self.cfg.instance_template.format(attributes=attributes, category=category).split())

    def instance_embeddings(self) -> np.ndarray:
        """[K, D] the noise-free embedding of every instance (rows in instances-table order)."""
        self._need_instances()
        return self._emb

    def _need_instances(self) -> None:
        if self._inst is None:
            raise UserError("sim_vlm needs the explore instances table to encode masks or images; "
                            "pass instances= to build_encoder (procedural scenes only; use encoder=open_clip "
                            "for recorded scenes)")

    def _rows(self, instance: np.ndarray) -> np.ndarray:
        """Instance ids [H, W] -> table rows [H, W] (-1 where no instance)."""
        inst = np.asarray(instance).astype(np.int64)
        pos = np.searchsorted(self._sorted_ids, inst)
        pos = np.clip(pos, 0, max(len(self._sorted_ids) - 1, 0))
        found = (inst >= 0) & (self._sorted_ids[pos] == inst) if len(self._sorted_ids) else np.zeros(inst.shape, bool)
        bad = (inst >= 0) & ~found
        if bad.any():
            raise UserError(f"sim_vlm: instance id {int(inst[bad][0])} in the instance buffer is not in the "
                            "instances table; the explore artifact is inconsistent, re-run explore")
        return np.where(found, self._sorted_rows[pos], -1)

    def _confused(self, row: int, rng: np.random.Generator) -> np.ndarray:
        """Embedding of instance ``row`` seen as one of the ``confusion_top_k`` most similar categories
        (softmax over text similarity), with the same attributes and jitter."""
        c = self._cat_of[row]
        if len(self.catalogue) < 2:
            return self._emb[row].astype(np.float64)
        other = int(self._confusion_top[c][rng.choice(self._confusion_top.shape[1], p=self._confusion_p[c])])
        t = self.text.encode_text([self._inst_text(self._attrs[row], self.catalogue[other])])[0]
        return _normalise(t + self.cfg.instance_jitter * self._jit[row])

    def noise_sigma(self, area_frac: np.ndarray, depth_m: np.ndarray, trunc: np.ndarray) -> np.ndarray:
        """Noise norm per mask from area fraction (0..1), mean depth (m, NaN = unknown) and truncation (0..1)."""
        c = self.cfg
        a = np.maximum(np.asarray(area_frac, np.float64), 1e-9)
        d = np.nan_to_num(np.asarray(depth_m, np.float64), nan=c.ref_depth_m)
        s = (c.base_noise
             + c.small_noise * np.maximum(0.0, np.log2(c.ref_area_frac / a))
             + c.far_noise * np.maximum(0.0, d - c.ref_depth_m)
             + c.trunc_noise * np.asarray(trunc, np.float64))
        return np.minimum(s, c.max_noise)

    def _features(self, weights: np.ndarray, sigma: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """weights [M, K] (non-negative), sigma [M] -> features [M, D]."""
        M = weights.shape[0]
        out = np.zeros((M, self.dim), np.float64)
        for m in range(M):
            w = weights[m]
            noise = rng.standard_normal(self.dim) / np.sqrt(self.dim)
            confuse = rng.random() < self.cfg.confusion_prob
            if w.sum() <= 0:
                out[m] = noise                                # nothing known under the mask: pure noise
                continue
            nz = np.nonzero(w)[0]
            emb = self._emb[nz].astype(np.float64)
            if confuse:
                emb[np.argmax(w[nz])] = self._confused(int(nz[np.argmax(w[nz])]), rng)
            mix = _normalise((w[nz, None] * emb).sum(0))
            out[m] = mix + sigma[m] * noise
        return _normalise(out).astype(np.float32)

    # ---------------------------------------------------------------------------------- masks
    def encode_masks(self, rgb: np.ndarray, labels: np.ndarray, instance=None, depth=None) -> np.ndarray:
        """[M, D] float32, L2-normalised; row m is label m of ``labels`` [H, W] (-1 none)."""
        self._need_instances()
        if instance is None:
            raise UserError("sim_vlm needs the instance buffer of the frame (procedural scenes); "
                            "use perception.encoder=open_clip for recorded scenes")
        labels = np.asarray(labels)
        if labels.shape != np.asarray(instance).shape:
            raise UserError(f"sim_vlm: labels {labels.shape} and instance buffer {np.asarray(instance).shape} differ")
        M = int(labels.max()) + 1 if labels.size else 0
        if M <= 0:
            return np.zeros((0, self.dim), np.float32)
        rows = self._rows(instance)
        K = len(self._ids)
        ok = labels >= 0
        lab = labels[ok].astype(np.int64)
        r = rows[ok]
        has = r >= 0
        counts = np.bincount(lab[has] * K + r[has], minlength=M * K).reshape(M, K).astype(np.float64)
        area = np.bincount(lab, minlength=M)[:M]
        sigma = self.noise_sigma(area / labels.size, mean_depth(labels, depth, M), border_fraction(labels, M))
        rng = frame_rng(self.seed, labels, np.asarray(instance), salt=2)
        return self._features(counts, sigma, rng)

    # ---------------------------------------------------------------------------------- image
    def encode_image(self, rgb: np.ndarray, instance=None, depth=None) -> np.ndarray:
        """[D] float32: the goal image seen as one region with a centre prior (see module doc)."""
        self._need_instances()
        if instance is None:
            raise UserError("sim_vlm encodes image goals through their instance buffer; the goal image has "
                            "none (recorded scenes need encoder=open_clip)")
        c = self.cfg
        inst = np.asarray(instance)
        H, W = inst.shape
        rows = self._rows(inst)
        yy, xx = np.mgrid[0:H, 0:W]
        diag = np.hypot(H, W)
        prior = np.exp(-0.5 * (((yy - (H - 1) / 2) ** 2 + (xx - (W - 1) / 2) ** 2)
                               / (c.image_center_sigma * diag) ** 2))
        K = len(self._ids)
        has = rows >= 0
        w = np.bincount(rows[has], weights=prior[has], minlength=K)[:K]
        w = w * np.where(self._structure, c.image_structure_weight, 1.0)
        if w.sum() <= 0:
            sigma = np.array([c.max_noise])
        else:
            main = int(np.argmax(w))
            lab = np.where(rows == main, 0, -1)
            sigma = self.noise_sigma(np.array([(rows == main).mean()]), mean_depth(lab, depth, 1),
                                     border_fraction(lab, 1))
        rng = frame_rng(self.seed, inst, salt=3)
        return self._features(w[None], sigma, rng)[0]

