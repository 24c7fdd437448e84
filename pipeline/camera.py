"""Camera models and the one place where pose conventions are converted.

Frames
------
* World: Habitat's frame, x right, y up, z backward, metres.
* Habitat camera (RUB): x right, y up, z backward (looks along -z).
* OpenCV camera (RDF): x right, y down, z forward (looks along +z).

Inside the pipeline a pose is an OpenCV RDF *camera-to-world* 4x4 matrix
(float64 on disk, float32 in compute). A Habitat RUB pose is a rotation
quaternion and a position; :func:`habitat_to_c2w` and :func:`c2w_to_habitat`
convert between the two (``R_rdf = R_rub @ diag(1, -1, -1)``, position
unchanged). Internally quaternions are (qx, qy, qz, qw); files that write the
scalar first (GOAT-Core's ``local_pos.txt``: Habitat ``globalpose``,
"w, x, y, z") are reordered with :func:`quat_reorder`. No other module flips axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import UserError

# RUB -> RDF: flip y and z of the camera axes.
RUB_TO_RDF = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels; (cx, cy) is the principal point, pixel centres at integers."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> "Intrinsics":
        """Square pixels, principal point at the image centre ((W-1)/2, (H-1)/2)."""
        f = (width / 2.0) / np.tan(np.deg2rad(hfov_deg) / 2.0)
        return cls(width, height, float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0)

    def scaled(self, scale: float) -> "Intrinsics":
        """Intrinsics of the same camera rendered at ``scale`` x the resolution (pixel-centre convention)."""
        w, h = int(round(self.width * scale)), int(round(self.height * scale))
        sx, sy = w / self.width, h / self.height
        return Intrinsics(w, h, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)

    @property
    def K(self) -> np.ndarray:
        """[3, 3] float64 camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    @property
    def hfov_deg(self) -> float:
        return float(np.rad2deg(2 * np.arctan(self.width / (2 * self.fx))))

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}

    @classmethod
    def from_dict(cls, d: dict) -> "Intrinsics":
        return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]))


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) (qx, qy, qz, qw) [..., 4] -> rotation matrices [..., 3, 3]."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    r = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return r.reshape(q.shape[:-1] + (3, 3))


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] -> unit quaternions (qx, qy, qz, qw) [..., 4] with qw >= 0."""
    r = np.asarray(r, dtype=np.float64)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        t = np.trace(m)
        if t > 0:
            s = np.sqrt(t + 1.0) * 2
            out[i] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        else:
            j = int(np.argmax(np.diag(m)))
            k, l = (j + 1) % 3, (j + 2) % 3
            s = np.sqrt(1.0 + m[j, j] - m[k, k] - m[l, l]) * 2
            v = np.empty(4)
            v[j] = 0.25 * s
            v[k] = (m[k, j] + m[j, k]) / s
            v[l] = (m[l, j] + m[j, l]) / s
            v[3] = (m[l, k] - m[k, l]) / s
            out[i] = v
    out *= np.where(out[:, 3:4] < 0, -1.0, 1.0)
    return out.reshape(r.shape[:-2] + (4,))


QUAT_ORDERS = ("wxyz", "xyzw")


def quat_reorder(q: np.ndarray, src: str, dst: str = "xyzw") -> np.ndarray:
    """Quaternions [..., 4] written in component order ``src`` -> order ``dst`` (each ``wxyz`` or ``xyzw``)."""
    for o in (src, dst):
        if o not in QUAT_ORDERS:
            raise UserError(f"quaternion order {o!r} is not known; use one of {', '.join(QUAT_ORDERS)}")
    q = np.asarray(q, dtype=np.float64)
    return q[..., [src.index(c) for c in dst]]


def camera_up_world(c2w: np.ndarray) -> np.ndarray:
    """World direction [..., 3] of the camera's up axis (RDF: -y column; RUB +y) of RDF camera-to-world [..., 4, 4]."""
    return -np.asarray(c2w, dtype=np.float64)[..., :3, 1]


def habitat_to_c2w(quat_xyzw: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Habitat RUB camera pose(s) -> OpenCV RDF camera-to-world [..., 4, 4] float64."""
    rot = quat_to_rot(quat_xyzw) @ RUB_TO_RDF
    pos = np.asarray(position, dtype=np.float64)
    c2w = np.zeros(rot.shape[:-2] + (4, 4))
    c2w[..., :3, :3] = rot
    c2w[..., :3, 3] = pos
    c2w[..., 3, 3] = 1.0
    return c2w


def c2w_to_habitat(c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV RDF camera-to-world [..., 4, 4] -> (Habitat RUB quaternion xyzw [..., 4], position [..., 3])."""
    c2w = np.asarray(c2w, dtype=np.float64)
    return rot_to_quat(c2w[..., :3, :3] @ RUB_TO_RDF), c2w[..., :3, 3].copy()


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)) -> np.ndarray:
    """RDF camera-to-world [4, 4] at ``eye`` looking at ``target`` (world y up)."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)  # right = forward x up  (up is -y_cam)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = x, y, z, eye
    return c2w


def check_rigid(c2w: np.ndarray, where: str = "pose", tol: float = 1e-4) -> None:
    """Raise :class:`UserError` unless every [..., 4, 4] is a finite rigid transform."""
    c2w = np.asarray(c2w, dtype=np.float64)
    flat = c2w.reshape(-1, 4, 4)
    if not np.isfinite(flat).all():
        bad = int(np.where(~np.isfinite(flat).reshape(len(flat), -1).all(1))[0][0])
        raise UserError(f"{where} {bad}: pose has NaN/inf entries")
    r = flat[:, :3, :3]
    err = np.abs(r @ np.swapaxes(r, 1, 2) - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(r)
    bottom = np.abs(flat[:, 3] - [0, 0, 0, 1]).max(axis=1)
    bad = np.where((err > tol) | (np.abs(det - 1) > tol) | (bottom > tol))[0]
    if len(bad):
        raise UserError(f"{where} {int(bad[0])}: pose is not a rigid transform (rotation error {err[bad[0]]:.3g}, det {det[bad[0]]:.3g})")


def invert_rigid(c2w: np.ndarray) -> np.ndarray:
    """Inverse of rigid transform(s) [..., 4, 4] (camera-to-world <-> world-to-camera)."""
    c2w = np.asarray(c2w)
    out = np.zeros_like(c2w)
    rt = np.swapaxes(c2w[..., :3, :3], -1, -2)
    out[..., :3, :3] = rt
    out[..., :3, 3] = -(rt @ c2w[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1
    return out


def pixel_rays(intr: Intrinsics) -> np.ndarray:
    """Camera-frame (RDF) rays with z = 1 for every pixel centre, [H, W, 3] float64."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    return np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)


def backproject(depth: np.ndarray, intr: Intrinsics, c2w: np.ndarray) -> np.ndarray:
    """Depth map [H, W] (metres along the optical axis, z-depth) -> world points [H, W, 3] float64.

    Invalid depth (0, NaN) gives NaN points.
    """
    d = np.asarray(depth, dtype=np.float64)
    d = np.where(np.isfinite(d) & (d > 0), d, np.nan)
    pts_cam = pixel_rays(intr) * d[..., None]
    return pts_cam @ c2w[:3, :3].T + c2w[:3, 3]


def project(points: np.ndarray, intr: Intrinsics, c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points [N, 3] -> (pixel coords (u, v) [N, 2], z-depth [N]) for the RDF camera ``c2w``."""
    w2c = invert_rigid(np.asarray(c2w, dtype=np.float64))
    p = np.asarray(points, dtype=np.float64) @ w2c[:3, :3].T + w2c[:3, 3]
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([intr.fx * p[:, 0] / z + intr.cx, intr.fy * p[:, 1] / z + intr.cy], axis=-1)
    return uv, z
