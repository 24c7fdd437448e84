"""Ablation ``memory.quantizer=autoencoder``: a per-scene autoencoder latent splatted per Gaussian.

LangSplat-style alternative to the codebook (the paper's comparison):

1. an MLP autoencoder compresses the scene's mask features (D) to a ``latent``-dim code
   (3 by default) and decodes it back (output L2-normalised); loss = MSE + (1 - cosine);
2. per-Gaussian latents are rendered (geometry frozen) and fitted to each pixel's mask latent
   (L1 over mask pixels with a high silhouette);
3. query: decode every Gaussian's latent, cosine with the goal embedding, keep the highest
   scoring ``top_fraction`` of the Gaussians, cluster them on the ground plane (connected
   cells of ``cluster_cell_m``), rank clusters by their mean score, location = mean position.

For query speed the latents are binned on a regular grid (``query_grid`` cells per axis, the
mean latent of each occupied cell decoded once per query); ``query_grid = 0`` decodes every
Gaussian exactly.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from scipy import ndimage
from tqdm import tqdm

from pipeline.errors import StageFailed, UserError
from pipeline.memory.data import View
from pipeline.memory.features import subsample_per_group, view_pixels
from pipeline.memory.ranking import GROUND, as_query, distinct_top_k
from pipeline.memory.render import RenderFn, normalised_by_alpha


class LatentAutoencoder(nn.Module):
    """MLP D -> hidden... -> latent -> ...hidden -> D (decoder output L2-normalised)."""

    def __init__(self, dim: int, latent: int, hidden: list[int]):
        super().__init__()
        widths = [dim, *hidden, latent]
        enc: list[nn.Module] = []
        for a, b in zip(widths[:-1], widths[1:]):
            enc += [nn.Linear(a, b), nn.ReLU()]
        self.encoder = nn.Sequential(*enc[:-1])
        back = widths[::-1]
        dec: list[nn.Module] = []
        for a, b in zip(back[:-1], back[1:]):
            dec += [nn.Linear(a, b), nn.ReLU()]
        self.decoder = nn.Sequential(*dec[:-1])

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder(x)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.decoder(z), dim=-1)

    def decoder_arrays(self) -> dict[str, np.ndarray]:
        """Decoder weights as ``layer{i}_weight`` [out, in] / ``layer{i}_bias`` [out] float32 arrays."""
        out = {}
        lins = [m for m in self.decoder if isinstance(m, nn.Linear)]
        for i, lin in enumerate(lins):
            out[f"layer{i}_weight"] = lin.weight.detach().numpy().astype(np.float32)
            out[f"layer{i}_bias"] = lin.bias.detach().numpy().astype(np.float32)
        return out


def decode_numpy(layers: list[tuple[np.ndarray, np.ndarray]], z: np.ndarray) -> np.ndarray:
    """The stored decoder applied to latents z [M, latent] -> L2-normalised features [M, D] (ReLU between layers)."""
    h = np.asarray(z, dtype=np.float32)
    for i, (w, b) in enumerate(layers):
        h = h @ w.T + b
        if i < len(layers) - 1:
            np.maximum(h, 0, out=h)
    return h / np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)


def train_autoencoder(feats: torch.Tensor, cfg, generator: torch.Generator, progress: bool = False) -> LatentAutoencoder:
    """Fit the autoencoder to the mask features feats [R, D] (full batch, Adam)."""
    torch.manual_seed(int(torch.randint(2**31 - 1, (1,), generator=generator)))
    model = LatentAutoencoder(feats.shape[1], cfg.latent, list(cfg.hidden))
    opt = torch.optim.Adam(model.parameters(), lr=cfg.ae_lr)
    for it in tqdm(range(cfg.ae_iters), desc="memory: autoencoder", disable=not progress, leave=False):
        rec = model.decode(model.encode(feats))
        loss = F.mse_loss(rec, feats) + (1 - (rec * feats).sum(1)).mean()
        if not torch.isfinite(loss):
            raise StageFailed(f"memory: non-finite autoencoder loss at step {it}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return model.eval()


def learn_latents(render_fn: RenderFn, n: int, views: list[View], targets: torch.Tensor, cfg, cfg_feat,
                  generator: torch.Generator, progress: bool = False) -> torch.Tensor:
    """Per-Gaussian latents [n, latent] fitted so that the rendered latent matches each pixel's mask latent.

    targets [R, latent] is the encoded feature of every row of the mask table.
    """
    lat = (0.01 * torch.randn(n, targets.shape[1], generator=generator)).requires_grad_(True)
    opt = torch.optim.Adam([lat], lr=cfg.render_lr)
    order: list[int] = []
    for it in tqdm(range(cfg.render_iters), desc="memory: latent splatting", disable=not progress, leave=False):
        if not order:
            order = torch.randperm(len(views), generator=generator).tolist()
        view = views[order.pop()]
        img, alpha = render_fn(view, lat)
        idx, lab = view_pixels(view, alpha, cfg_feat.min_silhouette)
        keep = subsample_per_group(lab, cfg_feat.max_pixels_per_mask, generator)
        idx, lab = idx[keep], lab[keep]
        if len(idx) == 0:
            continue
        pred = normalised_by_alpha(img, alpha).reshape(-1, lat.shape[1])[idx]
        loss = (pred - targets[view.rows[lab]]).abs().sum(1).mean()
        if not torch.isfinite(loss):
            raise StageFailed(f"memory: non-finite latent loss at step {it} (frame {view.frame})")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return lat.detach()


class AutoencoderIndex:
    """Query index of the autoencoder ablation (same ``query`` API as :class:`MemoryIndex`)."""

    quantizer = "autoencoder"

    def __init__(self, latents: np.ndarray, means: np.ndarray, opacity: np.ndarray,
                 layers: list[tuple[np.ndarray, np.ndarray]], qcfg):
        """``qcfg``: the query config (``localize.lagmemo``, :class:`pipeline.memory.config.QueryConfig`)."""
        acfg = qcfg.autoencoder
        keep = np.asarray(opacity, dtype=np.float32) >= float(qcfg.min_opacity)
        if not keep.any():
            raise UserError("autoencoder memory: no Gaussian passes localize.lagmemo.min_opacity; lower it")
        self.means = np.ascontiguousarray(np.asarray(means, dtype=np.float32)[keep])      # [N', 3]
        lat = np.asarray(latents, dtype=np.float32)[keep]                                  # [N', L]
        self.layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in layers]
        self.dim = int(self.layers[-1][0].shape[0])
        self.nms_radius = float(qcfg.nms_radius)
        self.top_fraction = float(acfg.top_fraction)
        self.cell = float(acfg.cluster_cell_m)
        self.min_cluster = int(acfg.min_cluster_gaussians)
        grid = int(acfg.query_grid)
        if grid > 0:
            lo, hi = lat.min(0), lat.max(0)
            step = np.maximum(hi - lo, 1e-6) / grid
            cell = np.minimum(((lat - lo) / step).astype(np.int64), grid - 1)
            key = (cell * (grid ** np.arange(lat.shape[1]))).sum(1)
            uniq, self.code = np.unique(key, return_inverse=True)
            sums = np.zeros((len(uniq), lat.shape[1]), np.float64)
            np.add.at(sums, self.code, lat)
            self.codes = (sums / np.bincount(self.code)[:, None]).astype(np.float32)       # [B, L] mean latents
        else:
            self.code, self.codes = np.arange(len(lat)), lat
        self.decoded = decode_numpy(self.layers, self.codes)                               # [B, D]

    @staticmethod
    def from_artifact(art, qcfg=None) -> "AutoencoderIndex":
        fz = art.zarr("features")
        dz = art.zarr("decoder")
        n_layers = int(dz.attrs.get("n_layers", 0)) or len([k for k in dz.array_keys() if k.endswith("_weight")])
        layers = [(dz[f"layer{i}_weight"][:], dz[f"layer{i}_bias"][:]) for i in range(n_layers)]
        if qcfg is None:
            from pipeline.memory.config import QueryConfig
            qcfg = QueryConfig()
        return AutoencoderIndex(fz["feature"][:], fz["means"][:], fz["opacity"][:], layers, qcfg)

    def gaussian_scores(self, embedding) -> np.ndarray:
        """Cosine similarity [N'] of every (opaque) Gaussian's decoded latent with the goal embedding."""
        return (self.decoded @ as_query(embedding, self.dim))[self.code]

    def query(self, embedding, top_k: int = 5) -> tuple[np.ndarray, np.ndarray]:
        """Top-k cluster locations [k', 3] float32 and scores [k'] (k' <= top_k when fewer clusters exist)."""
        s = self.gaussian_scores(embedding)
        n_top = int(min(len(s), max(self.min_cluster * top_k, round(self.top_fraction * len(s)))))
        top = np.argpartition(-s, n_top - 1)[:n_top]
        g = self.means[top][:, GROUND]
        cell = np.floor(g / self.cell).astype(np.int64)
        cell -= cell.min(0)
        occ = np.zeros(tuple(cell.max(0) + 1), dtype=bool)
        occ[cell[:, 0], cell[:, 1]] = True
        comp, n_comp = ndimage.label(occ, structure=np.ones((3, 3), dtype=bool))
        lab = comp[cell[:, 0], cell[:, 1]] - 1                                           # [n_top] 0..n_comp-1
        cnt = np.bincount(lab, minlength=n_comp)
        mean_s = np.bincount(lab, weights=s[top], minlength=n_comp) / np.maximum(cnt, 1)
        ok = cnt >= min(self.min_cluster, int(cnt.max()))
        ids = np.nonzero(ok)[0]
        loc = np.stack([np.bincount(lab, weights=self.means[top][:, j], minlength=n_comp)[ids] / cnt[ids]
                        for j in range(3)], 1).astype(np.float32)
        order = np.argsort(-mean_s[ids], kind="stable")
        pick = distinct_top_k(order, loc, top_k, self.nms_radius)
        return loc[pick], mean_s[ids][pick].astype(np.float32)
