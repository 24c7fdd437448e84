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
        return self.score_masks(rgb, depth, labels, emb, threshold)

    def score_masks(self, rgb, depth, labels: np.ndarray, emb: np.ndarray, threshold: float) -> Verdict:
        """The best eligible mask of ``labels`` [H, W] (int, -1 = none) by its feature's cosine with ``emb``
        [D]: masks under ``min_mask_frac`` of the frame or with a median depth beyond ``max_depth_m`` never
        count. The frame rule scores the segmenter's masks; the calibration also scores other masks with it."""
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

    def frame_threshold(self, goal: GoalQuery, rank: int = 1) -> float:
        """The frame rule's raw-cosine threshold for the goal's modality (embedding scores) at the candidate of
        memory rank ``rank`` (1 = the memory's best; frontier frames and calibration use 1): the modality's
        threshold plus ``frame_rank_step`` x (rank - 1)."""
        base = float(self.cfg.image_threshold if goal.modality == "image" else self.cfg.text_threshold)
        return base + float(self.cfg.frame_rank_step[goal.modality]) * (max(int(rank), 1) - 1)

    def check(self, rgb: np.ndarray, depth: np.ndarray, goal: GoalQuery, rank: int = 1) -> Verdict:
        """Does the frame (rgb [H, W, 3] uint8, depth [H, W] metres) show ``goal``? ``rank``: the memory rank of
        the candidate being verified (:meth:`frame_threshold`; ORB inlier counts take no rank step)."""
        self.n_calls += 1
        depth = np.asarray(depth, np.float32)
        if goal.modality == "image" and str(self.cfg.image_mode) == "orb":
            return self._orb(rgb, depth, goal)
        return self._sensor(rgb, depth, goal.embedding, self.frame_threshold(goal, rank))


def pixels_to_world(pixels: np.ndarray, depth: np.ndarray, c2w: np.ndarray, intr) -> np.ndarray:
    """[N, 3] world points of the ``pixels`` [H, W] bool with valid depth (RDF camera-to-world ``c2w``)."""
    from pipeline.camera import pixel_rays

    m = pixels & (depth > 0)
    rays = pixel_rays(intr)[m]                         # [N, 3], z = 1
    p = rays * depth[m][:, None]
    return p @ np.asarray(c2w)[:3, :3].T + np.asarray(c2w)[:3, 3]


# -- the object-hypothesis verifier -----------------------------------------------------------------

@dataclass
class FrameMasks:
    """The masks of one frame as the on-site verifier sees them (segmented and embedded once)."""

    features: np.ndarray          # [M, D] float32, L2-normalised
    centres: np.ndarray           # [M, 3] world, median of each mask's back-projected points (NaN: no valid depth)
    ok: np.ndarray                # [M] bool: at least min_mask_frac of the frame, valid depth, median depth <= max_depth_m
    points: list                  # [M] of [P, 3] world points of each mask (every pixel with valid depth)
    camera: np.ndarray = None     # [3] world position of the camera


@dataclass
class GoalVectors:
    """What a goal is compared with on site: its query row(s) and the distractor names' embeddings."""

    query: np.ndarray             # [D] float32, L2-normalised
    distractors: np.ndarray       # [K, D] float32 (names within same_label_cos of the query removed)
    distractor_weight: float
    threshold: float


class Hypothesis:
    """One object at a 3-D position, seen in several frames: per frame the gated mask the verifier picked
    (its feature, its world points and its own score)."""

    def __init__(self, xyz, memory_score: float = 0.0):
        self.xyz = np.asarray(xyz, np.float64).reshape(3)      # [3] world
        self.memory_score = float(memory_score)                # the memory's relative retrieval score (<= 0)
        self.features: list[np.ndarray] = []                   # per view [D]
        self.points: list[np.ndarray] = []                     # per view [P, 3] world
        self.view_scores: list[float] = []
        self.sources: list[str] = []                           # per view: approach | face | look | frontier
        self.frames: dict[int, bool] = {}                      # frame number -> the position was in view

    @property
    def n_views(self) -> int:
        return len(self.features)

    def add(self, feature: np.ndarray, points: np.ndarray, score: float, source: str = "") -> None:
        self.sources.append(source)
        self.features.append(np.asarray(feature, np.float32))
        self.points.append(np.asarray(points, np.float64).reshape(-1, 3))
        self.view_scores.append(float(score))

    def footprint_xz(self) -> np.ndarray:
        """[P, 2] ground-plane points of every view's mask."""
        pts = np.concatenate(self.points) if self.points else np.zeros((0, 3))
        return pts[:, [0, 2]]


def central_mask(labels: np.ndarray, min_frac: float) -> int:
    """The label of a goal picture's central object: the mask under the centre pixel when it covers at
    least ``min_frac`` of the picture, else the mask (of that size) whose pixels lie nearest to the centre
    on average; -1 when no mask is that large."""
    H, W = labels.shape
    M = int(labels.max()) + 1 if labels.size else 0
    if M <= 0:
        return -1
    area = np.bincount(labels[labels >= 0].ravel(), minlength=M)[:M] / labels.size
    c = int(labels[H // 2, W // 2])
    if c >= 0 and area[c] >= min_frac:
        return c
    rr, cc = np.nonzero(labels >= 0)
    lab = labels[rr, cc]
    d = np.hypot((rr - (H - 1) / 2) / H, (cc - (W - 1) / 2) / W)
    mean_d = np.bincount(lab, weights=d, minlength=M)[:M] / np.maximum(np.bincount(lab, minlength=M)[:M], 1)
    mean_d = np.where(area >= min_frac, mean_d, np.inf)
    m = int(np.argmin(mean_d))
    return m if np.isfinite(mean_d[m]) else -1


class ObjectVerifier(Verifier):
    """On-site verification by object hypotheses (pixels, depth, the agent's pose and the query only).

    * **Look at the candidate**: a frame counts only when the candidate's 3-D position projects into the
      image (``edge_margin_px`` inside) in front of the camera and no nearer than ``occlusion_tol_m`` behind
      the frame's depth there (:meth:`visible`); only masks whose median back-projected point lies within
      ``gate_m`` of the candidate on the ground plane are candidates' masks (:meth:`gated`).
    * **One object, several views**: per frame the gated mask with the highest score (``pick=best``) or the
      one nearest to the candidate (``pick=nearest``) joins the hypothesis; views are fused by the mean of
      their normalised features (``fusion=mean``) or by the mean of their scores (``fusion=score_mean``).
    * **Relative to distractors**: score = cos(fused, query) - ``distractor_weight`` x the best cosine with
      the ``distractors`` names (names within ``same_label_cos`` of the query are dropped: they name the
      goal). Image goals compare with the whole picture's embedding, its central object's
      (:func:`central_mask` of the same segmenter) or their normalised mean (``image_query``).
    * **With the memory**: the combined score adds ``memory_weight`` x the candidate's retrieval score
      relative to the list's best (<= 0); the per-modality ``accept`` threshold decides.
    """

    def __init__(self, segmenter, encoder, cfg, intrinsics):
        super().__init__(segmenter, encoder, cfg)
        self.intr = intrinsics
        names = [str(n) for n in cfg.distractors]
        self.name_emb = np.asarray(encoder.encode_text(names), np.float32) if names else np.zeros((0, 1), np.float32)
        self._goals: dict[str, GoalVectors] = {}
        self._rays = None

    # -- the goal side
    def goal_vectors(self, goal: GoalQuery) -> GoalVectors:
        if goal.goal_id in self._goals:
            return self._goals[goal.goal_id]
        c = self.cfg
        q = np.asarray(goal.embedding, np.float32).reshape(-1)
        if goal.modality == "image" and str(c.image_query) != "whole" and goal.image is not None:
            cen = self.central_embedding(goal.image)
            if cen is not None:
                q = cen if str(c.image_query) == "central" else q / max(np.linalg.norm(q), 1e-12) + cen
        q = q / max(float(np.linalg.norm(q)), 1e-12)
        d = self.name_emb
        if len(d) and d.shape[1] == q.shape[0]:
            d = d[(d @ q) < float(c.same_label_cos)]
        else:
            d = np.zeros((0, q.shape[0]), np.float32)
        mod = goal.modality if goal.modality in ("object", "text", "image") else "object"
        gv = GoalVectors(q.astype(np.float32), d.astype(np.float32), float(c.distractor_weight[mod]),
                         float(c.accept[mod]))
        self._goals[goal.goal_id] = gv
        return gv

    def central_embedding(self, rgb: np.ndarray) -> np.ndarray | None:
        """[D] embedding of a goal picture's central object (RGB only, as GOAT-Core gives it), or None."""
        labels = np.asarray(self.segmenter.segment(np.asarray(rgb, np.uint8), None))
        m = central_mask(labels, float(self.cfg.min_mask_frac))
        if m < 0:
            return None
        f = np.asarray(self.encoder.encode_masks(np.asarray(rgb, np.uint8), labels), np.float32)[m]
        return f / max(float(np.linalg.norm(f)), 1e-12)

    def score_feature(self, f: np.ndarray, gv: GoalVectors) -> np.ndarray:
        """Relative score of features ``f`` [..., D] against the goal (module rule), [...]."""
        f = np.asarray(f, np.float32)
        s = f @ gv.query
        if gv.distractor_weight != 0 and len(gv.distractors):
            s = s - gv.distractor_weight * (f @ gv.distractors.T).max(axis=-1)
        return s

    # -- the frame side
    def frame_masks(self, rgb: np.ndarray, depth: np.ndarray, c2w: np.ndarray) -> FrameMasks:
        """Segment and embed one frame; each mask's world points and median centre (module doc)."""
        self.n_calls += 1
        depth = np.asarray(depth, np.float32)
        labels, _ = self.segmenter.segment_with_scores(rgb, depth)
        M = int(labels.max()) + 1 if labels.size else 0
        if M <= 0:
            return FrameMasks(np.zeros((0, 1), np.float32), np.zeros((0, 3)), np.zeros(0, bool), [],
                              np.asarray(c2w, np.float64)[:3, 3].copy())
        feats = np.asarray(self.encoder.encode_masks(rgb, labels, depth=depth), np.float32)   # [M, D]
        if self._rays is None:
            from pipeline.camera import pixel_rays
            self._rays = pixel_rays(self.intr)                                                 # [H, W, 3]
        c2w = np.asarray(c2w, np.float64)
        valid = (labels >= 0) & (depth > 0)
        lab = labels[valid]
        pc = self._rays[valid] * depth[valid][:, None]                                         # [N, 3] camera
        pw = pc @ c2w[:3, :3].T + c2w[:3, 3]                                                   # [N, 3] world
        area = np.bincount(labels[labels >= 0].ravel(), minlength=M)[:M] / labels.size
        order = np.argsort(lab, kind="stable")
        bounds = np.searchsorted(lab[order], np.arange(M + 1))
        centres = np.full((M, 3), np.nan)
        ok = np.zeros(M, bool)
        points = []
        zv = pc[:, 2]                                                                          # [N] z-depth
        for m in range(M):
            idx = order[bounds[m]: bounds[m + 1]]
            points.append(pw[idx])
            if len(idx):
                centres[m] = np.median(pw[idx], axis=0)
                ok[m] = area[m] >= float(self.cfg.min_mask_frac) and \
                    float(np.median(zv[idx])) <= float(self.cfg.max_depth_m)
        return FrameMasks(feats, centres, ok, points, c2w[:3, 3].copy())

    def visible(self, xyz, depth: np.ndarray, c2w: np.ndarray) -> bool:
        """Does the frame look at the 3-D position ``xyz`` (module doc)?"""
        from pipeline.camera import project

        uv, z = project(np.asarray(xyz, np.float64).reshape(1, 3), self.intr, np.asarray(c2w, np.float64))
        z = float(z[0])
        if not np.isfinite(z) or z <= 0.05:
            return False
        u, v = float(uv[0, 0]), float(uv[0, 1])
        m = float(self.cfg.edge_margin_px)
        W, H = self.intr.width, self.intr.height
        if not (m - 0.5 <= u <= W - 0.5 - m and m - 0.5 <= v <= H - 0.5 - m):
            return False
        if z > float(self.cfg.max_depth_m) + float(self.cfg.gate_m):
            return False
        c, r = int(round(u)), int(round(v))
        win = np.asarray(depth, np.float32)[max(r - 1, 0): r + 2, max(c - 1, 0): c + 2]
        win = win[win > 0]
        if len(win) == 0:
            return False
        return float(np.median(win)) >= z - float(self.cfg.occlusion_tol_m)

    def check_gated(self, rgb: np.ndarray, depth: np.ndarray, c2w: np.ndarray, goal: GoalQuery, xyz,
                    rank: int = 1) -> tuple[Verdict, np.ndarray]:
        """The frame rule at a candidate ``xyz`` [3] (world) of memory rank ``rank``: the best-scoring eligible
        mask among those within ``gate_m`` of it (:meth:`gated`), the same raw cosine and thresholds as
        :meth:`check`. Returns the verdict (``pixels`` None) and the mask's world points [P, 3] (empty when
        no mask is gated)."""
        fm = self.frame_masks(rgb, depth, c2w)
        idx = self.gated(fm, xyz)
        if len(idx) == 0:
            return Verdict(False, -1.0, None), np.zeros((0, 3))
        thr = self.frame_threshold(goal, rank)
        sims = fm.features[idx] @ np.asarray(goal.embedding, np.float32)                 # [G]
        j = int(np.argmax(sims))
        s = float(sims[j])
        return Verdict(s >= thr, s, None), fm.points[int(idx[j])]

    def gated(self, fm: FrameMasks, xyz) -> np.ndarray:
        """Indices of the eligible masks whose centre lies within ``gate_m`` of ``xyz`` (ground plane)."""
        if len(fm.ok) == 0:
            return np.zeros(0, np.int64)
        p = np.asarray(xyz, np.float64).reshape(3)
        d = np.hypot(fm.centres[:, 0] - p[0], fm.centres[:, 2] - p[2])
        return np.nonzero(fm.ok & (d <= float(self.cfg.gate_m)))[0]

    def observe(self, hyp: Hypothesis, fm: FrameMasks, goal: GoalQuery, source: str = "") -> bool:
        """Add this frame's view of ``hyp`` (the picked gated mask); False when no gated mask."""
        idx = self.gated(fm, hyp.xyz)
        if len(idx) == 0:
            return False
        gv = self.goal_vectors(goal)
        s = self.score_feature(fm.features[idx], gv)                                  # [G]
        if str(self.cfg.pick) == "nearest":
            d = np.hypot(fm.centres[idx, 0] - hyp.xyz[0], fm.centres[idx, 2] - hyp.xyz[2])
            j = int(np.argmin(d))
        else:
            j = int(np.argmax(s))
        m = int(idx[j])
        hyp.add(fm.features[m], fm.points[m], float(s[j]), source)
        return True

    def onsite_score(self, hyp: Hypothesis, goal: GoalQuery) -> float:
        """The fused score of a hypothesis (-inf with no view)."""
        if hyp.n_views == 0:
            return float("-inf")
        if str(self.cfg.fusion) == "score_mean":
            return float(np.mean(hyp.view_scores))
        f = np.mean([v / max(float(np.linalg.norm(v)), 1e-12) for v in hyp.features], axis=0)
        f = f / max(float(np.linalg.norm(f)), 1e-12)
        return float(self.score_feature(f, self.goal_vectors(goal)))

    def combined_score(self, hyp: Hypothesis, goal: GoalQuery) -> float:
        return self.onsite_score(hyp, goal) + float(self.cfg.memory_weight) * hyp.memory_score

    def threshold(self, goal: GoalQuery) -> float:
        return self.goal_vectors(goal).threshold


def build_verifier(perception_cfg, verify_cfg, intrinsics) -> ObjectVerifier:
    """The navigation verifier of the configured perception backends (both rules: ``check`` is the frame
    rule, the hypothesis methods the object rule)."""
    from pipeline.perception import build_encoder, build_segmenter

    return ObjectVerifier(build_segmenter(perception_cfg, intrinsics=intrinsics), build_encoder(perception_cfg),
                          verify_cfg, intrinsics)
