"""GOAT-Core data I/O: exploration recordings and goal-query folders (reader and writer).

Recording layout, as the LagMemo recorder writes it and its reference mapping reader reads it
(``../shared/goat-core/README.md``; ``pieceHk/lagmemo_mapping``,
``3DReconstruction/datasets/gradslam_datasets/lagmemo.py``)::

    <root>/dataset/<short>/rgb/img<k>.png     RGB (the folder may be called images/ instead)
    <root>/dataset/<short>/depth/img<k>.npy   float z-depth in metres, [H, W] or [H, W, 1]
    <root>/dataset/<short>/local_pos.txt      "idx qw qx qy qz px py pz" per frame: Habitat
                                              globalpose, RUB camera-to-world, w first

``<root>`` is ``paths.goat_core``; ``<short>`` is ``4ok``, ``5cd``, ``nfv``, ``tee`` (tried lower-case
and as in :data:`SCENE_IDS`; other scenes: the id's hash). Also accepted (older layouts):
``<root>/[dataset/]<full id or hash>/<scene.sequence>/`` and ``<root>/<short>/``. Frames pair with
pose lines by order: the i-th image in natural sort order (``img2`` before ``img10``) with the i-th
non-empty pose line; the idx column is not used, extra trailing pose lines are ignored (warning).
:func:`resolve_recording` returns the exact files the reader reads. Poses are converted with
:mod:`pipeline.camera` only.

Query layout::

    <queries>/<scene hash>/<episode>/<NN><category>/pos.txt        "[x, y, z]" per ground-truth instance
                                                  /language.txt   object (<= 3 words) or text goal
                                                  /label.txt      image goal (category name)
                                                  /[01]*0.png     the goal image (absent in the public copy)
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from pipeline.camera import QUAT_ORDERS, Intrinsics, c2w_to_habitat, camera_up_world, habitat_to_c2w, quat_reorder
from pipeline.errors import UserError

log = logging.getLogger(__name__)

DOWNLOAD_HINT = ("download the GOAT-Core exploration recordings (see ../shared/goat-core/README.md) and set "
                 "paths.goat_core (or GOAT_CORE_DIR) to the folder that holds them")
SCENE_IDS = {"5cd": "00853-5cdEh9F2hJL", "4ok": "00877-4ok3usBNeis", "Nfv": "00880-Nfvxx8J5NCo",
             "Tee": "00800-TEEsavR23oF"}
POSE_FILE = "local_pos.txt"
COLOUR_DIRS = ("rgb", "images")   # the reference reader falls back to images/ when rgb/ is missing
DEPTH_DIR = "depth"
POSE_FORMAT = "idx qw qx qy qz px py pz"
IMAGE_RE = re.compile(r"^[01].*0\.png$")
NUM_RE = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
OBJECT_MAX_WORDS = 3


def scene_hash(full_id: str) -> str:
    """``00853-5cdEh9F2hJL`` -> ``5cdEh9F2hJL`` (a bare hash is returned unchanged)."""
    return full_id.split("-", 1)[1] if "-" in full_id else full_id


def short_id(full_id: str) -> str:
    """Short id of the ``dataset/<short>`` layout: ``5cd`` for ``00853-5cdEh9F2hJL`` (:data:`SCENE_IDS`),
    otherwise the id's hash."""
    for short, full in SCENE_IDS.items():
        if full_id in (full, scene_hash(full)):
            return short
    return scene_hash(full_id)


def natural_key(name: str) -> list:
    """Sort key that orders digit runs by value: ``img2`` before ``img10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


# ------------------------------------------------------------------------------------------
# recordings
# ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RecordingLayout:
    """The files of one recording; ``rgb[i]`` and ``depth[i]`` pair with pose line ``i``."""

    folder: Path
    pose_file: Path
    rgb: tuple[Path, ...]    # every colour frame, natural sort order
    depth: tuple[Path, ...]  # the depth file of each colour frame (same stem)
    keep: tuple[int, ...]    # frame positions that are read (scene.frame_stride / scene.max_frames)

    def files(self) -> list[Path]:
        """Every file the reader reads: the pose file, then the kept colour frames, then their depth frames."""
        return [self.pose_file, *(self.rgb[i] for i in self.keep), *(self.depth[i] for i in self.keep)]


@dataclass
class Recording:
    rgb: np.ndarray        # [F, H, W, 3] uint8
    depth: np.ndarray      # [F, H, W] float32 metres, 0 = invalid
    c2w: np.ndarray        # [F, 4, 4] float64 OpenCV RDF camera-to-world, Habitat world
    frame_ids: np.ndarray  # [F] int64 frame positions in the recording (= 0-based pose line)
    intrinsics: Intrinsics
    path: Path
    pose_order: str = "wxyz"    # quaternion order the pose file was read with
    poses_ignored: int = 0      # trailing pose lines beyond the frame count


@dataclass
class PoseFile:
    """``local_pos.txt``, one entry per parsed non-empty line."""

    path: Path
    idx: np.ndarray      # [P] int64 idx column (not used for pairing)
    line_no: np.ndarray  # [P] int64 1-based line numbers
    c2w: np.ndarray      # [P, 4, 4] float64 OpenCV RDF camera-to-world
    order: str           # quaternion order used: wxyz | xyzw
    ignored: int = 0     # non-empty lines after the first n_frames, not parsed


def recording_candidates(root: str | Path, full_id: str, sequence: str = "0") -> list[Path]:
    """Recording folders tried for a scene, in order (the reference ``dataset/<short>`` layout first)."""
    root = Path(root)
    short = short_id(full_id)
    shorts = list(dict.fromkeys([short.lower(), short]))
    cands = [root / "dataset" / s for s in shorts] + [root / s for s in shorts]
    cands += [root / base / n / str(sequence) for base in ("", "dataset") for n in (full_id, scene_hash(full_id))]
    return list(dict.fromkeys(cands))


def recording_dir(root: str | Path, full_id: str, sequence: str = "0") -> Path:
    """The folder of one recording; UserError naming every layout tried when none exists."""
    cands = recording_candidates(root, full_id, sequence)
    for c in cands:
        if (c / POSE_FILE).is_file():
            return c
    raise UserError(f"GOAT-Core recording not found: expected {cands[0] / POSE_FILE} (also tried "
                    f"{', '.join(str(c) for c in cands[1:])}); {DOWNLOAD_HINT}")


def recording_layout(folder: str | Path, stride: int = 1, max_frames: int = 0) -> RecordingLayout:
    """List and pair the files of the recording in ``folder`` (no file is read); keep every
    ``stride``-th frame, at most ``max_frames`` (0 = all). UserError for a missing colour folder,
    no frames, or a colour frame without its depth file (or the reverse)."""
    folder = Path(folder)
    pose_file = folder / POSE_FILE
    if not pose_file.is_file():
        raise UserError(f"GOAT-Core recording not found: expected {pose_file}; {DOWNLOAD_HINT}")
    cdir = next((folder / d for d in COLOUR_DIRS if (folder / d).is_dir()), None)
    if cdir is None:
        raise UserError(f"{folder}: no colour folder {' or '.join(d + '/' for d in COLOUR_DIRS)} "
                        f"(one img<k>.png per frame)")
    rgb = sorted(cdir.glob("img*.png"), key=lambda p: natural_key(p.name))
    if not rgb:
        raise UserError(f"{cdir}: no colour frames img<k>.png")
    ddir = folder / DEPTH_DIR
    depth = {p.stem: p for p in ddir.glob("img*.npy")}
    missing = [p for p in rgb if p.stem not in depth]
    if missing:
        raise UserError(f"{missing[0]}: colour frame without its depth file {ddir / (missing[0].stem + '.npy')} "
                        f"({len(missing)} of {len(rgb)} colour frames have none)")
    extra = sorted(set(depth) - {p.stem for p in rgb}, key=natural_key)
    if extra:
        raise UserError(f"{depth[extra[0]]}: depth frame without its colour file {cdir / (extra[0] + '.png')} "
                        f"({len(extra)} such depth files)")
    keep = list(range(0, len(rgb), max(int(stride), 1)))
    if max_frames and max_frames > 0:
        keep = keep[:max_frames]
    return RecordingLayout(folder, pose_file, tuple(rgb), tuple(depth[p.stem] for p in rgb), tuple(keep))


def resolve_recording(root: str | Path, scene) -> RecordingLayout:
    """The recording of a ``kind=goat_core`` scene config under ``root`` (``paths.goat_core``):
    folder found among :func:`recording_candidates`, frames selected by ``scene.frame_stride`` /
    ``scene.max_frames``. ``.files()`` lists exactly what :func:`read_recording` reads."""
    if not scene.full_id:
        raise UserError(f"scene {scene.name}: scene.full_id is empty; set it to the HM3D id, e.g. 00853-5cdEh9F2hJL")
    return recording_layout(recording_dir(root, scene.full_id, scene.sequence), scene.frame_stride, scene.max_frames)


def _up_angle_deg(q_raw: np.ndarray, order: str) -> np.ndarray:
    """Angle [P] (degrees) between the camera up axis and world +y for quaternions written in ``order``."""
    up_y = camera_up_world(habitat_to_c2w(quat_reorder(q_raw, order), np.zeros(q_raw.shape[:-1] + (3,))))[..., 1]
    return np.rad2deg(np.arccos(np.clip(up_y, -1.0, 1.0)))


def pose_order_of(q_raw: np.ndarray, line_no: np.ndarray, path: Path, order: str = "auto",
                  upright_tol_deg: float = 45.0) -> str:
    """The quaternion order of ``q_raw`` [P, 4] (as written): ``order`` itself, or for ``auto`` the one
    order under which every camera is upright (up axis within ``upright_tol_deg`` of world +y).

    For a unit quaternion the two orders give exactly opposite up-axis y components
    (``1 - 2(q1^2 + q3^2)`` vs ``1 - 2(q0^2 + q2^2)``), so one line never looks upright both ways; "both
    orders upright" means some lines are upright only read w first and others only read w last.
    """
    if order not in ("auto", *QUAT_ORDERS):
        raise UserError(f"scene.pose_order={order!r} is not known; use auto, wxyz (Habitat globalpose) or xyzw")
    if not 0.0 < upright_tol_deg < 90.0:
        raise UserError(f"scene.upright_tol_deg={upright_tol_deg} must be in (0, 90) degrees")
    ang = {o: _up_angle_deg(q_raw, o) for o in QUAT_ORDERS}
    ok = {o: ang[o] <= upright_tol_deg for o in QUAT_ORDERS}
    if order != "auto":
        if not ok[order].all():
            bad = int(np.argmax(~ok[order]))
            log.warning("%s: read as %s, %d of %d cameras are not upright (line %d: up axis %.0f deg from world +y); "
                        "check scene.pose_order", path, order, int((~ok[order]).sum()), len(q_raw),
                        int(line_no[bad]), ang[order][bad])
        return order
    for o in QUAT_ORDERS:
        if ok[o].all():
            return o
    w, x = ok["wxyz"], ok["xyzw"]
    if w.any() and x.any():
        raise UserError(f"{path}: the pose lines disagree on the quaternion order: {int(w.sum())} of {len(w)} give "
                        f"upright cameras only read w first (e.g. line {int(line_no[np.argmax(w)])}), {int(x.sum())} "
                        f"only read w last (e.g. line {int(line_no[np.argmax(x)])}); write every line as "
                        f"'{POSE_FORMAT}' or set scene.pose_order=wxyz|xyzw")
    best = "wxyz" if w.sum() >= x.sum() else "xyzw"
    bad = int(np.argmax(~ok[best]))
    raise UserError(f"{path}: neither quaternion order gives upright cameras (read w first {int(w.sum())} of {len(w)} "
                    f"lines are upright, read w last {int(x.sum())}; line {int(line_no[bad])}: up axis "
                    f"{ang['wxyz'][bad]:.0f} / {ang['xyzw'][bad]:.0f} deg from world +y, tolerance "
                    f"scene.upright_tol_deg={upright_tol_deg:g}); expected Habitat poses '{POSE_FORMAT}' without "
                    f"roll or pitch, or set scene.pose_order=wxyz|xyzw")


def read_poses(path: str | Path, order: str = "auto", upright_tol_deg: float = 45.0,
               n_frames: int | None = None) -> PoseFile:
    """``local_pos.txt`` -> :class:`PoseFile` (Habitat RUB pose -> RDF camera-to-world by :mod:`pipeline.camera`).

    ``order``: quaternion component order of the file, ``wxyz`` (the real files), ``xyzw`` or ``auto``
    (see :func:`pose_order_of`). ``n_frames``: only the first that many non-empty lines are parsed;
    the lines after them are counted in ``ignored`` (the reference reader ignores them too).
    """
    path = Path(path)
    lines = [(ln, line) for ln, line in enumerate(path.read_text().splitlines(), 1) if line.strip()]
    ignored = max(len(lines) - n_frames, 0) if n_frames is not None else 0
    idx, vals, line_no = [], [], []
    for ln, line in lines[:len(lines) - ignored]:
        parts = line.replace(",", " ").split()
        if len(parts) != 8:
            raise UserError(f"{path}:{ln}: expected '{POSE_FORMAT}', got {line.strip()!r}")
        try:
            nums = [float(v) for v in parts]
        except ValueError:
            raise UserError(f"{path}:{ln}: non-numeric pose entry {line.strip()!r}") from None
        if not np.all(np.isfinite(nums)):
            raise UserError(f"{path}:{ln}: pose has NaN/inf entries; fix or drop that frame")
        idx.append(int(nums[0]))
        vals.append(nums[1:])
        line_no.append(ln)
    if not vals:
        raise UserError(f"{path}: no poses; the file must list one '{POSE_FORMAT}' line per frame")
    v, line_no = np.asarray(vals), np.asarray(line_no, np.int64)   # [P, 7], [P]
    off = np.abs(np.linalg.norm(v[:, :4], axis=1) - 1) > 1e-2
    if off.any():
        raise UserError(f"{path}:{int(line_no[np.argmax(off)])}: non-unit quaternion; expected '{POSE_FORMAT}'")
    used = pose_order_of(v[:, :4], line_no, path, order, upright_tol_deg)
    return PoseFile(path, np.asarray(idx, np.int64), line_no, habitat_to_c2w(quat_reorder(v[:, :4], used), v[:, 4:]),
                    used, ignored)


def read_depth(path: Path, depth_scale: float | None = None) -> np.ndarray:
    """One depth frame ``.npy`` -> float32 metres (shape as stored). Never unpickles (``allow_pickle=False``).

    The unit rule: with ``depth_scale`` (metres per stored unit, ``scene.depth_scale``) every value is
    multiplied by it; without it float depth is taken as metres and integer depth (uint16 millimetres,
    as many RGB-D recorders write it) is refused, since reading it as metres would be silently wrong.
    One-line UserError for a ``.npz`` archive, an object or non-numeric array, or an unreadable file.
    """
    try:
        d = np.load(path, allow_pickle=False)
    except (ValueError, TypeError, OSError, EOFError) as e:
        raise UserError(f"{path}: not a readable .npy depth array ({' '.join(str(e).split())})") from None
    if not isinstance(d, np.ndarray):  # np.load returns an NpzFile for a .npz archive, whatever the name
        if hasattr(d, "close"):
            d.close()
        raise UserError(f"{path}: a .npz archive saved under a .npy name; save each depth frame with np.save "
                        f"(one [H, W] float array of metres per file)")
    if d.dtype.kind in "iu":
        if depth_scale is None:
            raise UserError(f"{path}: integer depth ({d.dtype}); set scene.depth_scale to the metres per unit "
                            f"(0.001 for millimetres) or store float metres")
    elif d.dtype.kind != "f":
        raise UserError(f"{path}: depth of dtype {d.dtype}; expected float metres (or integer units with "
                        f"scene.depth_scale)")
    d = d.astype(np.float32)
    return d * np.float32(depth_scale) if depth_scale is not None else d


def read_recording(source: RecordingLayout | str | Path, intr_full: Intrinsics, scale: float = 1.0,
                   depth_range: tuple[float, float] = (0.0, np.inf), pose_order: str = "auto",
                   upright_tol_deg: float = 45.0, progress: bool = True,
                   depth_scale: float | None = None) -> Recording:
    """Read a recording: a :class:`RecordingLayout` (its kept frames) or a recording folder (every frame).

    Frame i pairs with pose line i (see the module docstring). Images must match ``intr_full``'s
    size; frames are resized by ``scale`` (RGB area-averaged, depth nearest); depth outside
    ``depth_range`` (metres) becomes 0. Depth units (:func:`read_depth`): ``depth_scale`` metres per
    stored unit (``scene.depth_scale``); None reads float depth as metres and refuses integer depth.
    """
    layout = source if isinstance(source, RecordingLayout) else recording_layout(source)
    n_frames = len(layout.rgb)
    poses = read_poses(layout.pose_file, pose_order, upright_tol_deg, n_frames)
    n_poses = len(poses.c2w)
    if n_poses < n_frames:
        raise UserError(f"{layout.pose_file}: {n_poses} poses but {n_frames} RGB frames in {layout.rgb[0].parent}; "
                        f"every frame needs one pose line (the i-th image in natural sort order pairs with the "
                        f"i-th line)")
    if poses.ignored:
        log.warning("%s: %d pose lines beyond the %d frames are ignored (frames pair with the first lines, "
                    "as in the reference reader)", layout.pose_file, poses.ignored, n_frames)
    log.info("%s: %d frames, quaternion order %s (scene.pose_order=%s)", layout.pose_file, n_frames, poses.order,
             pose_order)
    keep = np.asarray(layout.keep, np.int64)
    intr = intr_full.scaled(scale) if scale != 1.0 else intr_full
    size = (intr_full.height, intr_full.width)
    rgbs, depths = [], []
    for i in tqdm(keep, desc="read GOAT-Core", disable=not progress, leave=False):
        rgb_file, depth_file = layout.rgb[i], layout.depth[i]
        img = cv2.imread(str(rgb_file), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError(f"{rgb_file}: not a readable PNG image")
        img = img[..., ::-1]
        d = read_depth(depth_file, depth_scale)
        if d.ndim == 3 and d.shape[-1] == 1:
            d = d[..., 0]                                             # [H, W, 1] -> [H, W]
        if img.shape[:2] != size or d.shape != size:
            raise UserError(f"{rgb_file}: image {img.shape[1]}x{img.shape[0]}, depth {depth_file.name} shape "
                            f"{d.shape}, but the camera config says {intr_full.width}x{intr_full.height}; set "
                            f"scene.camera.width/height")
        if not np.isfinite(d).all():
            raise UserError(f"{depth_file}: depth has NaN/inf values; store invalid depth as 0")
        if scale != 1.0:
            img = cv2.resize(img, (intr.width, intr.height), interpolation=cv2.INTER_AREA)
            d = cv2.resize(d, (intr.width, intr.height), interpolation=cv2.INTER_NEAREST)
        d = np.where((d >= depth_range[0]) & (d <= depth_range[1]), d, 0.0).astype(np.float32)
        rgbs.append(np.ascontiguousarray(img))
        depths.append(d)
    return Recording(np.stack(rgbs), np.stack(depths), poses.c2w[keep], keep, intr, layout.folder, poses.order,
                     poses.ignored)


def write_recording(folder: str | Path, rgb: np.ndarray, depth: np.ndarray, c2w: np.ndarray) -> Path:
    """Write frames [F, H, W, 3] uint8, depth [F, H, W] (metres) and RDF c2w [F, 4, 4] as a GOAT-Core
    recording folder as the recorder writes it: ``rgb/img<k>.png``, ``depth/img<k>.npy`` and
    ``local_pos.txt`` with '``idx qw qx qy qz px py pz``' (Habitat RUB pose, w first), k from 0."""
    folder = Path(folder)
    (folder / "rgb").mkdir(parents=True, exist_ok=True)
    (folder / DEPTH_DIR).mkdir(parents=True, exist_ok=True)
    if not (len(rgb) == len(depth) == len(c2w)):
        raise ValueError(f"{len(rgb)} rgb, {len(depth)} depth, {len(c2w)} poses")
    q, p = c2w_to_habitat(np.asarray(c2w, np.float64))
    q = quat_reorder(q, "xyzw", "wxyz")
    lines = []
    for k in range(len(rgb)):
        cv2.imwrite(str(folder / "rgb" / f"img{k}.png"), np.ascontiguousarray(np.asarray(rgb[k])[..., ::-1]))
        np.save(folder / DEPTH_DIR / f"img{k}.npy", np.asarray(depth[k], np.float32))
        lines.append(" ".join([str(k)] + [repr(float(v)) for v in q[k]] + [repr(float(v)) for v in p[k]]))
    (folder / POSE_FILE).write_text("\n".join(lines) + "\n")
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
    dirs = []
    for g in goals:  # every folder is checked before any is written
        d = folder / str(int(g["episode"])) / f"{int(g['subtask']):02d}{g['category']}"
        if "/" in str(g["category"]) or "\\" in str(g["category"]) or d.resolve().parent != (folder / str(int(g["episode"]))).resolve():
            raise UserError(f"goal {g.get('goal_id', '?')}: category {g['category']!r} cannot name a query folder "
                            f"inside {folder} (no '/' or '\\')")
        dirs.append(d)
    for g, d in zip(goals, dirs):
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
