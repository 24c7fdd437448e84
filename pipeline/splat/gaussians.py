"""Parameter container of the isotropic Gaussian map.

Parameters (leaf tensors, optimised directly):

* ``means``          ``[N, 3]`` world positions, metres (Habitat world frame).
* ``rgb``            ``[N, 3]`` colour in 0..1, stored un-activated (as SplaTAM) and
  clamped to 0..1 after every optimiser step (:meth:`Gaussians.clamp_`).
* ``log_radius``     ``[N]`` log of the isotropic standard deviation in metres.
* ``logit_opacity``  ``[N]`` logit of the opacity (0..1 after the sigmoid).

Adding and pruning replace the tensors, so an optimiser built by
:meth:`Gaussians.optimizer` is valid until the next :meth:`add` / :meth:`prune`;
the mapper builds a fresh one for every frame (as SplaTAM does).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

_NAMES = ("means", "rgb", "log_radius", "logit_opacity")


@dataclass
class LearningRates:
    """Per-parameter Adam learning rates (SplaTAM defaults) and Adam's epsilon."""

    means: float = 1.0e-4
    rgb: float = 2.5e-3
    log_radius: float = 1.0e-3
    logit_opacity: float = 0.05
    eps: float = 1.0e-15

    @classmethod
    def from_config(cls, cfg) -> "LearningRates":
        return cls(cfg.lr_means, cfg.lr_rgb, cfg.lr_log_radius, cfg.lr_opacity, cfg.adam_eps)


class Gaussians:
    """Isotropic Gaussians with pre-activation parameters (see module docstring)."""

    def __init__(
        self,
        means: torch.Tensor,
        rgb: torch.Tensor,
        log_radius: torch.Tensor,
        logit_opacity: torch.Tensor,
    ):
        n = means.shape[0]
        if means.shape != (n, 3) or rgb.shape != (n, 3) or log_radius.shape != (n,) or logit_opacity.shape != (n,):
            raise ValueError(
                "Gaussians: expected means [N,3], rgb [N,3], log_radius [N], logit_opacity [N]; got "
                f"{tuple(means.shape)}, {tuple(rgb.shape)}, {tuple(log_radius.shape)}, {tuple(logit_opacity.shape)}"
            )
        self.means = means.detach().float().clone().requires_grad_(True)
        self.rgb = rgb.detach().float().clone().requires_grad_(True)
        self.log_radius = log_radius.detach().float().clone().requires_grad_(True)
        self.logit_opacity = logit_opacity.detach().float().clone().requires_grad_(True)

    # --- construction -------------------------------------------------------------
    @classmethod
    def empty(cls, device: torch.device | str = "cpu") -> "Gaussians":
        z = lambda *s: torch.zeros(s, dtype=torch.float32, device=device)  # noqa: E731
        return cls(z(0, 3), z(0, 3), z(0), z(0))

    @classmethod
    def from_activated(
        cls, means: torch.Tensor, rgb: torch.Tensor, radius: torch.Tensor, opacity: torch.Tensor
    ) -> "Gaussians":
        """From world means [N,3], rgb [N,3] 0..1, radius [N] metres (> 0), opacity [N] in (0, 1)."""
        return cls(means, rgb, torch.log(radius), torch.logit(opacity))

    @classmethod
    def from_numpy(cls, arrays: dict, device: torch.device | str = "cpu") -> "Gaussians":
        """From a dict with the keys of :meth:`to_numpy` (e.g. a ``gaussians.zarr`` group)."""
        t = {k: torch.as_tensor(np.asarray(arrays[k], dtype=np.float32), device=device) for k in _NAMES}
        return cls(**t)

    def to_numpy(self) -> dict[str, np.ndarray]:
        """``{means [N,3], rgb [N,3], log_radius [N], logit_opacity [N]}`` float32 arrays."""
        return {k: getattr(self, k).detach().cpu().numpy().astype(np.float32) for k in _NAMES}

    # --- views ----------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.means.shape[0])

    @property
    def device(self) -> torch.device:
        return self.means.device

    @property
    def radius(self) -> torch.Tensor:
        """Activated radius ``[N]`` (metres), differentiable."""
        return torch.exp(self.log_radius)

    @property
    def opacity(self) -> torch.Tensor:
        """Activated opacity ``[N]`` in 0..1, differentiable."""
        return torch.sigmoid(self.logit_opacity)

    def parameters(self) -> list[torch.Tensor]:
        return [getattr(self, k) for k in _NAMES]

    # --- editing --------------------------------------------------------------------
    def _replace(self, **values: torch.Tensor) -> None:
        for k, v in values.items():
            setattr(self, k, v.detach().contiguous().requires_grad_(True))

    @torch.no_grad()
    def add(self, means: torch.Tensor, rgb: torch.Tensor, radius: torch.Tensor, opacity: torch.Tensor) -> None:
        """Append Gaussians given activated values (means [M,3], rgb [M,3], radius [M] m, opacity [M])."""
        dev = self.device
        new = {
            "means": means.float().to(dev),
            "rgb": rgb.float().to(dev),
            "log_radius": torch.log(radius.float().to(dev)),
            "logit_opacity": torch.logit(opacity.float().to(dev)),
        }
        self._replace(**{k: torch.cat([getattr(self, k).detach(), new[k]], dim=0) for k in _NAMES})

    @torch.no_grad()
    def keep(self, mask: torch.Tensor) -> None:
        """Keep only the Gaussians where ``mask`` ([N] bool) is true."""
        self._replace(**{k: getattr(self, k).detach()[mask] for k in _NAMES})

    @torch.no_grad()
    def prune_mask(self, min_opacity: float, max_radius: float) -> torch.Tensor:
        """``[N]`` bool, true for Gaussians to remove: opacity < ``min_opacity`` or radius > ``max_radius`` (m)."""
        return (self.opacity < min_opacity) | (self.radius > max_radius)

    def prune(self, min_opacity: float, max_radius: float) -> int:
        """Remove Gaussians by the prune rule (:meth:`prune_mask`); returns how many were removed."""
        drop = self.prune_mask(min_opacity, max_radius)
        n = int(drop.sum())
        if n:
            self.keep(~drop)
        return n

    @torch.no_grad()
    def clamp_(self) -> None:
        """Keep colours in 0..1 (applied after each optimiser step)."""
        self.rgb.clamp_(0.0, 1.0)

    def all_finite(self) -> bool:
        return all(bool(torch.isfinite(p).all()) for p in self.parameters())

    # --- optimisation -------------------------------------------------------------------
    def optimizer(self, lr: LearningRates) -> torch.optim.Adam:
        """Adam over the current tensors with one parameter group per parameter."""
        groups = [
            {"params": [self.means], "lr": lr.means, "name": "means"},
            {"params": [self.rgb], "lr": lr.rgb, "name": "rgb"},
            {"params": [self.log_radius], "lr": lr.log_radius, "name": "log_radius"},
            {"params": [self.logit_opacity], "lr": lr.logit_opacity, "name": "logit_opacity"},
        ]
        return torch.optim.Adam(groups, lr=0.0, eps=lr.eps)
