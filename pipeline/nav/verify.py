"""On-site verification of a goal on the agent's own frames (pixels, depth and the query only).

* object / text goals: the offline sensor (the configured segmenter, classical by default, and
  encoder, tinyvlm by default) segments the frame and embeds every mask; the best mask's cosine
  with the query embedding (the one localize encoded) must reach ``text_threshold``.
* image goals, ``image_mode=orb``: ORB keypoints (OpenCV, no weights) of the goal picture and the
  frame, both upscaled by ``orb_upscale`` (the renders are 80-160 px wide), Hamming matches with
  Lowe's ratio test and a RANSAC homography; accepted with at least ``orb_min_inliers`` inliers.
  The matched region is the inlier keypoints of the frame.
* image goals, ``image_mode=embedding``: as object goals, with the goal image's tinyvlm embedding and
  ``image_threshold``.

Masks smaller than ``min_mask_frac`` of the frame or farther than ``max_depth_m`` (median depth) are
never accepted. A verdict carries the matched pixels so that the policy can project them through
depth onto the map. The thresholds are config values chosen on dev houses by
:mod:`pipeline.nav.calibrate` (which scores frames with this class, unchanged).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass
class GoalQuery:
    goal_id: str
    modality: str                 # object | text | image
    embedding: np.ndarray         # [D] float32 L2-normalised (localize's goal embedding)
    image: np.ndarray | None = None   # [h, w, 3] uint8 goal picture (image goals)


@dataclass
class Verdict:
    accepted: bool
    score: float                  # cosine (sensor) or inlier count (orb)
    pixels: np.ndarray | None     # [H, W] bool matched pixels (None when nothing matched)


def _gray(rgb: np.ndarray, scale: float) -> np.ndarray:
    g = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8), cv2.COLOR_RGB2GRAY)
    if scale != 1.0:
        g = cv2.resize(g, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    return g


def orb_detector(cfg):
    p = int(cfg.orb_patch)
    return cv2.ORB_create(nfeatures=int(cfg.orb_features), edgeThreshold=p, patchSize=p, fastThreshold=10)


def orb_keypoints(rgb: np.ndarray, cfg) -> tuple[list, np.ndarray | None]:
    """(keypoints, descriptors [N, 32] uint8 or None) of ``rgb`` at ``orb_upscale``."""
    return orb_detector(cfg).detectAndCompute(_gray(rgb, float(cfg.orb_upscale)), None)


def orb_inliers(goal_kd, frame_kd, cfg) -> tuple[int, np.ndarray]:
    """(RANSAC homography inlier count, inlier frame keypoints [K, 2] in upscaled pixels)."""
    (kg, dg), (kf, df) = goal_kd, frame_kd
    if dg is None or df is None or len(kg) < 4 or len(kf) < 4:
        return 0, np.zeros((0, 2))
    pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(dg, df, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < float(cfg.orb_ratio) * p[1].distance]
    if len(good) < 4:
        return 0, np.zeros((0, 2))
    src = np.float32([kg[m.queryIdx].pt for m in good])
    dst = np.float32([kf[m.trainIdx].pt for m in good])
    H, inl = cv2.findHomography(src, dst, cv2.RANSAC, float(cfg.ransac_px))
    if H is None or inl is None:
        return 0, np.zeros((0, 2))
    inl = inl.ravel().astype(bool)
    return int(inl.sum()), dst[inl]


class Verifier:
    """Decides whether a frame shows the goal (see module doc). ``segmenter`` / ``encoder`` are the
    perception backends (:func:`pipeline.perception.build_segmenter` / ``build_encoder``)."""

    def __init__(self, segmenter, encoder, cfg):
        self.segmenter, self.encoder, self.cfg = segmenter, encoder, cfg
        self._goal_kd: dict[str, tuple] = {}
        self.n_calls = 0

    def _sensor(self, rgb, depth, emb: np.ndarray, threshold: float) -> Verdict:
        labels, _ = self.segmenter.segment_with_scores(rgb, depth)
        M = int(labels.max()) + 1 if labels.size else 0
        if M <= 0:
            return Verdict(False, -1.0, None)
        feats = np.asarray(self.encoder.encode_masks(rgb, labels, depth=depth), np.float32)   # [M, D]
        sims = feats @ np.asarray(emb, np.float32)
        area = np.bincount(labels[labels >= 0].ravel(), minlength=M)[:M] / labels.size
        ok = area >= float(self.cfg.min_mask_frac)
        for m in np.nonzero(ok)[0]:
            d = depth[labels == m]
            d = d[d > 0]
            if len(d) == 0 or float(np.median(d)) > float(self.cfg.max_depth_m):
                ok[m] = False
        if not ok.any():
            return Verdict(False, -1.0, None)
        sims = np.where(ok, sims, -np.inf)
        m = int(np.argmax(sims))
        s = float(sims[m])
        return Verdict(s >= threshold, s, labels == m)

    def _orb(self, rgb, depth, goal: GoalQuery) -> Verdict:
        if goal.goal_id not in self._goal_kd:
            self._goal_kd[goal.goal_id] = orb_keypoints(goal.image, self.cfg)
        n, pts = orb_inliers(self._goal_kd[goal.goal_id], orb_keypoints(rgb, self.cfg), self.cfg)
        if n == 0:
            return Verdict(False, 0.0, None)
        s = float(self.cfg.orb_upscale)
        H, W = depth.shape
        px = np.zeros((H, W), bool)
        c = np.clip((pts[:, 0] / s).astype(int), 0, W - 1)
        r = np.clip((pts[:, 1] / s).astype(int), 0, H - 1)
        px[r, c] = True
        px &= depth > 0
        near = px.any() and float(np.median(depth[px])) <= float(self.cfg.max_depth_m)
        return Verdict(bool(n >= int(self.cfg.orb_min_inliers) and near), float(n), px if px.any() else None)

    def check(self, rgb: np.ndarray, depth: np.ndarray, goal: GoalQuery) -> Verdict:
        """Does the frame (rgb [H, W, 3] uint8, depth [H, W] metres) show ``goal``?"""
        self.n_calls += 1
        depth = np.asarray(depth, np.float32)
        if goal.modality == "image":
            if str(self.cfg.image_mode) == "orb":
                return self._orb(rgb, depth, goal)
            return self._sensor(rgb, depth, goal.embedding, float(self.cfg.image_threshold))
        return self._sensor(rgb, depth, goal.embedding, float(self.cfg.text_threshold))


def pixels_to_world(pixels: np.ndarray, depth: np.ndarray, c2w: np.ndarray, intr) -> np.ndarray:
    """[N, 3] world points of the ``pixels`` [H, W] bool with valid depth (RDF camera-to-world ``c2w``)."""
    from pipeline.camera import pixel_rays

    m = pixels & (depth > 0)
    rays = pixel_rays(intr)[m]                         # [N, 3], z = 1
    p = rays * depth[m][:, None]
    return p @ np.asarray(c2w)[:3, :3].T + np.asarray(c2w)[:3, 3]
