"""GOAT-Core data I/O: exploration recordings and goal-query folders (reader and writer).

Layouts (``../shared/goat-core/README.md``)::

    <root>/<scene>/<seq>/rgb/img<k>.png      RGB
    <root>/<scene>/<seq>/depth/img<k>.npy    float depth, metres
    <root>/<scene>/<seq>/local_pos.txt       "idx qx qy qz qw px py pz" per frame (Habitat RUB camera pose)

    <queries>/<scene hash>/<episode>/<NN><category>/pos.txt        "[x, y, z]" per ground-truth instance
                                                  /language.txt   object (<= 3 words) or text goal
                                                  /label.txt      image goal (category name)
                                                  /[01]*0.png     the goal image (absent in the public copy)

``<root>`` is ``paths.goat_core``; ``<scene>`` is tried as the full id (``00853-5cdEh9F2hJL``)
and as the hash (``5cdEh9F2hJL``), directly under the root or under ``<root>/dataset``.
Poses are converted with :mod:`pipeline.camera` only.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from pipeline.camera import Intrinsics, c2w_to_habitat, habitat_to_c2w
from pipeline.errors import UserError

log = logging.getLogger(__name__)

DOWNLOAD_HINT = ("download the GOAT-Core exploration recordings (see ../shared/goat-core/README.md) and set "
                 "paths.goat_core (or GOAT_CORE_DIR) to the folder that holds them")
SCENE_IDS = {"5cd": "00853-5cdEh9F2hJL", "4ok": "00877-4ok3usBNeis", "Nfv": "00880-Nfvxx8J5NCo",
             "Tee": "00800-TEEsavR23oF"}
IMAGE_RE = re.compile(r"^[01].*0\.png$")
NUM_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
OBJECT_MAX_WORDS = 3


def scene_hash(full_id: str) -> str:
    """``00853-5cdEh9F2hJL`` -> ``5cdEh9F2hJL`` (a bare hash is returned unchanged)."""
    return full_id.split("-", 1)[1] if "-" in full_id else full_id


# ------------------------------------------------------------------------------------------
# recordings
# ------------------------------------------------------------------------------------------

@dataclass
class Recording:
    rgb: np.ndarray        # [F, H, W, 3] uint8
    depth: np.ndarray      # [F, H, W] float32 metres, 0 = invalid
    c2w: np.ndarray        # [F, 4, 4] float64 OpenCV RDF camera-to-world
    frame_ids: np.ndarray  # [F] int64 recording indices
    intrinsics: Intrinsics
    path: Path


def recording_dir(root: str | Path, full_id: str, sequence: str) -> Path:
    """The folder of one recording; UserError naming the expected path when none exists."""
    root = Path(root)
    names = [full_id, scene_hash(full_id)]
    cands = [root / base / n / str(sequence) for base in ("", "dataset") for n in names]
    for c in cands:
        if (c / "local_pos.txt").is_file():
            return c
    raise UserError(f"GOAT-Core recording not found: expected {cands[0]}/local_pos.txt (also tried "
                    f"{', '.join(str(c) for c in cands[1:])}); {DOWNLOAD_HINT}")


def read_poses(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``local_pos.txt`` -> (frame indices [F] int64, c2w [F, 4, 4])."""
    idx, vals = [], []
    for ln, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise UserError(f"{path}:{ln}: expected 'idx qx qy qz qw px py pz', got {line.strip()!r}")
        try:
            nums = [float(v) for v in parts]
        except ValueError:
            raise UserError(f"{path}:{ln}: non-numeric pose entry {line.strip()!r}") from None
        if not np.all(np.isfinite(nums)):
            raise UserError(f"{path}:{ln}: pose has NaN/inf entries; fix or drop that frame")
        idx.append(int(nums[0]))
        vals.append(nums[1:])
    if not vals:
        raise UserError(f"{path}: no poses; the file must list one 'idx qx qy qz qw px py pz' line per frame")
    v = np.asarray(vals)
    if np.any(np.abs(np.linalg.norm(v[:, :4], axis=1) - 1) > 1e-2):
        bad = int(np.argmax(np.abs(np.linalg.norm(v[:, :4], axis=1) - 1) > 1e-2))
        raise UserError(f"{path}: pose of frame {idx[bad]} has a non-unit quaternion; expected qx qy qz qw")
    return np.asarray(idx, np.int64), habitat_to_c2w(v[:, :4], v[:, 4:])


def _frame_index(p: Path) -> int:
    m = re.search(r"(\d+)", p.stem)
    return int(m.group(1)) if m else -1


def read_recording(folder: str | Path, intr_full: Intrinsics, scale: float = 1.0, stride: int = 1,
                   max_frames: int = 0, depth_range: tuple[float, float] = (0.0, np.inf),
                   progress: bool = True) -> Recording:
    """Read one recording folder. Images must match ``intr_full``'s size; frames are resized by
    ``scale`` (RGB area-averaged, depth nearest). Depth outside ``depth_range`` becomes 0."""
    folder = Path(folder)
    pose_file = folder / "local_pos.txt"
    if not pose_file.is_file():
        raise UserError(f"GOAT-Core recording not found: expected {pose_file}; {DOWNLOAD_HINT}")
    ids, c2w = read_poses(pose_file)
    rgb_files = {_frame_index(p): p for p in (folder / "rgb").glob("img*.png")}
    depth_files = {_frame_index(p): p for p in (folder / "depth").glob("img*.npy")}
    if len(rgb_files) != len(ids) or len(depth_files) != len(ids):
        raise UserError(f"{pose_file}: {len(ids)} poses but {len(rgb_files)} RGB frames in {folder / 'rgb'} and "
                        f"{len(depth_files)} depth frames in {folder / 'depth'}; every frame needs one pose line, "
                        f"one rgb/img<k>.png and one depth/img<k>.npy")
    missing = [int(i) for i in ids if i not in rgb_files or i not in depth_files]
    if missing:
        raise UserError(f"{pose_file}: frame {missing[0]} has a pose but no rgb/img{missing[0]}.png or "
                        f"depth/img{missing[0]}.npy in {folder}")
    keep = np.arange(0, len(ids), max(int(stride), 1))
    if max_frames and max_frames > 0:
        keep = keep[:max_frames]
    intr = intr_full.scaled(scale) if scale != 1.0 else intr_full
    rgbs, depths = [], []
    for i in tqdm(keep, desc="read GOAT-Core", disable=not progress, leave=False):
        k = int(ids[i])
        img = cv2.imread(str(rgb_files[k]), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError(f"{rgb_files[k]}: not a readable PNG image")
        img = img[..., ::-1]
        try:
            d = np.load(depth_files[k]).astype(np.float32)
        except (ValueError, OSError) as e:
            raise UserError(f"{depth_files[k]}: not a readable .npy depth array ({e})") from None
        d = d.squeeze()
        if img.shape[:2] != (intr_full.height, intr_full.width) or d.shape != (intr_full.height, intr_full.width):
            raise UserError(f"{rgb_files[k]}: image {img.shape[1]}x{img.shape[0]}, depth {d.shape[::-1]}, but the "
                            f"camera config says {intr_full.width}x{intr_full.height}; set scene.camera.width/height")
        if not np.isfinite(d).all():
            raise UserError(f"{depth_files[k]}: depth has NaN/inf values; store invalid depth as 0")
        if scale != 1.0:
            img = cv2.resize(img, (intr.width, intr.height), interpolation=cv2.INTER_AREA)
            d = cv2.resize(d, (intr.width, intr.height), interpolation=cv2.INTER_NEAREST)
        d = np.where((d >= depth_range[0]) & (d <= depth_range[1]), d, 0.0).astype(np.float32)
        rgbs.append(np.ascontiguousarray(img))
        depths.append(d)
    return Recording(np.stack(rgbs), np.stack(depths), c2w[keep], ids[keep], intr, folder)


def write_recording(folder: str | Path, rgb: np.ndarray, depth: np.ndarray, c2w: np.ndarray) -> Path:
    """Write frames [F, H, W, 3] uint8, depth [F, H, W] (metres) and RDF c2w [F, 4, 4] as a GOAT-Core recording."""
    folder = Path(folder)
    (folder / "rgb").mkdir(parents=True, exist_ok=True)
    (folder / "depth").mkdir(parents=True, exist_ok=True)
    if not (len(rgb) == len(depth) == len(c2w)):
        raise ValueError(f"{len(rgb)} rgb, {len(depth)} depth, {len(c2w)} poses")
    q, p = c2w_to_habitat(np.asarray(c2w, np.float64))
    lines = []
    for k in range(len(rgb)):
        cv2.imwrite(str(folder / "rgb" / f"img{k}.png"), np.ascontiguousarray(np.asarray(rgb[k])[..., ::-1]))
        np.save(folder / "depth" / f"img{k}.npy", np.asarray(depth[k], np.float32))
        lines.append(" ".join([str(k)] + [repr(float(v)) for v in q[k]] + [repr(float(v)) for v in p[k]]))
    (folder / "local_pos.txt").write_text("\n".join(lines) + "\n")
    return folder


# ------------------------------------------------------------------------------------------
# queries
# ------------------------------------------------------------------------------------------

@dataclass
class Query:
    episode: int
    subtask: int
    folder: Path
    category: str
    modality: str               # object | text | image
    query: str
    positions: np.ndarray       # [K, 3] float64 Habitat world
    image_path: Path | None = None

    @property
    def goal_id(self) -> str:
        return f"e{self.episode}_s{self.subtask:02d}"


def parse_positions(path: Path) -> np.ndarray:
    """``pos.txt`` -> [K, 3]: one "[x, y, z]" per non-empty line."""
    rows = []
    for ln, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        nums = NUM_RE.findall(line)
        if len(nums) != 3:
            raise UserError(f"{path}:{ln}: expected '[x, y, z]', got {line.strip()!r}")
        rows.append([float(v) for v in nums])
    if not rows:
        raise UserError(f"{path}: no ground-truth position; expected one '[x, y, z]' line per instance")
    return np.asarray(rows, np.float64)


def queries_scene_dir(queries_dir: str | Path, full_id: str) -> Path:
    queries_dir = Path(queries_dir)
    for name in (scene_hash(full_id), full_id):
        if (queries_dir / name).is_dir():
            return queries_dir / name
    raise UserError(f"GOAT-Core queries not found: expected {queries_dir / scene_hash(full_id)}; set "
                    f"scene.queries_dir to the folder holding <scene hash>/<episode>/<NN><category>/ "
                    f"(the real set is ../shared/goat-core/queries)")


def read_queries(queries_dir: str | Path, full_id: str) -> list[Query]:
    """All subtasks of one scene, in (episode, subtask) order. Modality by the reference rule:
    ``label.txt`` -> image; ``language.txt`` with at most 3 words -> object, else text."""
    sdir = queries_scene_dir(queries_dir, full_id)
    out = []
    eps = sorted((p for p in sdir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name))
    for ep in eps:
        for sub in sorted((p for p in ep.iterdir() if p.is_dir()), key=lambda p: p.name):
            m = re.match(r"^(\d+)(.*)$", sub.name)
            if not m:
                raise UserError(f"{sub}: subtask folders must be named <NN><category>, e.g. '04washing machine'")
            nn, category = int(m.group(1)), m.group(2).strip()
            pos = parse_positions(sub / "pos.txt") if (sub / "pos.txt").is_file() else None
            if pos is None:
                raise UserError(f"{sub}: missing pos.txt (one '[x, y, z]' line per ground-truth instance)")
            if (sub / "label.txt").is_file():
                label = (sub / "label.txt").read_text().strip() or category
                imgs = sorted(p for p in sub.iterdir() if p.is_file() and IMAGE_RE.match(p.name))
                out.append(Query(int(ep.name), nn, sub, category, "image", label, pos, imgs[0] if imgs else None))
            elif (sub / "language.txt").is_file():
                text = " ".join((sub / "language.txt").read_text().split())
                modality = "object" if len(text.split()) <= OBJECT_MAX_WORDS else "text"
                out.append(Query(int(ep.name), nn, sub, category, modality, text, pos))
            else:
                raise UserError(f"{sub}: neither language.txt (object/text goal) nor label.txt (image goal)")
    if not out:
        raise UserError(f"{sdir}: no subtask folders <episode>/<NN><category>/ found")
    return out


def queries_to_goals(queries: list[Query], image_size: tuple[int, int] | None = None) -> tuple[list[dict], dict]:
    """Goal rows (``goals.parquet`` schema) and goal images {rgb [G, H, W, 3] uint8} of GOAT-Core queries.

    Image goals whose image file is absent get ``scorable = False`` and a note, with one warning.
    ``image_size`` (W, H) resizes the goal images that exist (default: the first image's size).
    """
    rows, images = [], []
    missing = 0
    for q in queries:
        row = {"goal_id": q.goal_id, "episode": q.episode, "subtask": q.subtask, "modality": q.modality,
               "query": q.query, "category": q.category, "image_index": -1, "positions": q.positions.tolist(),
               "instance_ids": [], "split": "seen", "scorable": True, "note": ""}
        if q.modality == "image":
            if q.image_path is None:
                missing += 1
                row["scorable"] = False
                row["note"] = f"goal image missing: no [01]*0.png in {q.folder}"
            else:
                img = cv2.imread(str(q.image_path), cv2.IMREAD_COLOR)
                if img is None:
                    raise UserError(f"{q.image_path}: not a readable PNG goal image")
                img = img[..., ::-1]
                if image_size is None:
                    image_size = (img.shape[1], img.shape[0])
                if (img.shape[1], img.shape[0]) != tuple(image_size):
                    img = cv2.resize(img, tuple(image_size), interpolation=cv2.INTER_AREA)
                row["image_index"] = len(images)
                images.append(np.ascontiguousarray(img))
        rows.append(row)
    if missing:
        log.warning("%d of %d image goals have no goal image file (the public query copy ships none); "
                    "they are excluded from scoring (scorable=false)", missing,
                    sum(q.modality == "image" for q in queries))
    return rows, {"rgb": np.stack(images) if images else None, "missing_images": missing}


def write_queries(folder: str | Path, goals: list[dict], images: np.ndarray | None = None) -> Path:
    """Write goal rows as a GOAT-Core query folder ``<folder>/<episode>/<NN><category>/``.

    Object/text goals get ``language.txt`` (the query), image goals ``label.txt`` (the category) and
    ``0_goal_0.png`` from ``images[image_index]`` when available.
    """
    folder = Path(folder)
    for g in goals:
        d = folder / str(int(g["episode"])) / f"{int(g['subtask']):02d}{g['category']}"
        d.mkdir(parents=True, exist_ok=True)
        pos = np.asarray([list(p) for p in g["positions"]], np.float64).reshape(-1, 3)
        (d / "pos.txt").write_text("".join(f"[{x!r}, {y!r}, {z!r}]\n" for x, y, z in pos.tolist()))
        if g["modality"] == "image":
            (d / "label.txt").write_text(f"{g['category']}\n")
            if images is not None and int(g["image_index"]) >= 0:
                cv2.imwrite(str(d / "0_goal_0.png"), np.ascontiguousarray(images[int(g["image_index"])][..., ::-1]))
        else:
            (d / "language.txt").write_text(f"{g['query']}\n")
    return folder
