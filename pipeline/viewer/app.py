"""The viser web viewer: Gaussians, trajectory, keyframes, floor plan, memory entries and live queries.

``python -m pipeline view scene=demo`` (``make view SCENE=demo``) resolves the scene's
current artifact keys, reads them (computes nothing upstream) and serves a page on
``http://127.0.0.1:<view.port>``. World frame: Habitat's (y up, metres); camera poses
are OpenCV camera-to-world, which is also viser's frustum convention.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import UserError
from pipeline.viewer.data import SceneData, load_scene, mask_crops, resolve_artifacts
from pipeline.viewer.nav import NavData, Playback, outcome_line, playback
from pipeline.viewer.query import QueryEngine, QueryResult
from pipeline.viewer.text import clean, md_text, one_line

log = logging.getLogger("pipeline.viewer")

#: colours (RGB u8) of the methods' top-k markers, by method-name prefix
METHOD_COLOURS = {"lagmemo": (255, 128, 0), "vlmaps": (30, 120, 255)}
TRUTH_COLOUR = (20, 200, 60)
#: navigation playback colours: agent, walked trail, whole path, candidates, scan points, stop pose
NAV_COLOURS = {"agent": (230, 30, 30), "trail": (230, 30, 30), "path": (250, 170, 170), "candidate": (30, 90, 230),
               "scan": (255, 150, 0), "stop": (150, 40, 200)}
#: floor-plan colours of the house_image codes 0 unseen, 1 seen, 2 navigable, 3 occupied
FLOOR_COLOURS = np.array([[40, 40, 40], [120, 120, 120], [225, 225, 215], [70, 50, 40]], np.uint8)


def palette(n: int, seed: int = 0) -> np.ndarray:
    """[n, 3] f32 0..1 well-spread colours (golden-ratio hues), for cluster ids."""
    import colorsys

    h = (np.arange(max(n, 1)) * 0.618033988749895 + 0.1 * seed) % 1.0
    return np.array([colorsys.hsv_to_rgb(v, 0.75, 0.95) for v in h], np.float32)


def method_colour(method: str) -> tuple[int, int, int]:
    return next((c for p, c in METHOD_COLOURS.items() if method.startswith(p)), (200, 0, 200))


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _wxyz(R: np.ndarray) -> np.ndarray:
    import viser.transforms as tf

    return tf.SO3.from_matrix(np.asarray(R, np.float64)).wxyz


@dataclass
class ViewerState:
    """Server-side scene state (what tests and benchmarks inspect)."""

    markers: dict = field(default_factory=dict)     # method -> [(rank, xyz, score)] drawn
    result: QueryResult | None = None
    lines: list = field(default_factory=list)       # hit / miss line per method
    picked_entry: int | None = None
    colour_by: str = "rgb"
    n_queries: int = 0
    last_draw_ms: float | None = None
    nav: dict = field(default_factory=dict)         # navigation playback: method, goal_id, step, agent, nodes
    crops: list = field(default_factory=list)       # [size, size, 3] u8 mask crops shown for the picked entry


class Viewer:
    """One viser server over one scene's artifacts. ``start()`` draws everything and returns the URL."""

    def __init__(self, cfg, data: SceneData, engine: QueryEngine, nav: NavData | None = None, nav_missing: str = ""):
        self.cfg, self.view, self.data, self.engine = cfg, cfg.view, data, engine
        self.nav, self.nav_missing = nav, nav_missing     # nav_missing: the line shown when nav is None
        self.playback: Playback | None = None
        self._nav_nodes: dict = {}
        self._play_stop = threading.Event()
        self.state = ViewerState()
        self._lock = threading.Lock()
        self.server = None
        self._query_nodes: list = []
        self._splats = self._entries = None
        self._labels = None      # (texts, [L, D] embeddings) for nearest labels

    # ----------------------------------------------------------------------------- server
    def start(self) -> str:
        import viser

        logging.getLogger("websockets").setLevel(logging.WARNING)
        host = "0.0.0.0" if bool(self.view.share) else str(self.view.host)
        port = int(self.view.port) or free_port("127.0.0.1" if host != "0.0.0.0" else "0.0.0.0")
        self.server = viser.ViserServer(host=host, port=port, label=f"LagMemo viewer: {self.data.scene}", verbose=False)
        self.server.scene.set_up_direction("+y")
        self._set_initial_camera()
        self._draw_scene()
        self._build_gui()
        return self.url

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.server.get_port()}"

    def stop(self) -> None:
        self._play_stop.set()
        if self.server is not None:
            self.server.stop()
            self.server = None

    # ----------------------------------------------------------------------------- scene
    def _set_initial_camera(self) -> None:
        """A bird's-eye view over the floor plan's centre from its south-east, far enough to see the house."""
        d = self.data
        gz, gx = d.house.shape
        w, h = gx * d.cell_m, gz * d.cell_m
        c = np.array([d.origin_xz[0] + w / 2, d.floor_y, d.origin_xz[1] + h / 2])
        span = max(w, h)
        cam = self.server.initial_camera
        cam.look_at = tuple(c)
        cam.position = tuple(c + np.array([0.0, 0.9 * span, 0.55 * span]))
        cam.up = (0.0, 1.0, 0.0)

    def gaussian_colours(self, by: str) -> np.ndarray:
        """[N, 3] f32 0..1: the artifact's colours (``rgb``), or one colour per coarse / fine cluster."""
        d = self.data
        if by == "rgb":
            return d.rgb
        ids = d.coarse if by == "coarse" else d.entry
        if by not in ("coarse", "fine"):
            raise UserError(f"colour {by!r}: choose rgb, coarse or fine")
        pal = palette(int(ids.max()) + 2 if len(ids) else 1, seed=1 if by == "fine" else 0)
        out = pal[np.clip(ids, 0, None)]
        out[ids < 0] = 0.3
        return out

    def _splat_subset(self) -> np.ndarray:
        d = self.data
        cap = int(self.view.max_gaussians)
        if d.n <= cap:
            return np.arange(d.n)
        return np.sort(np.argsort(-d.opacity, kind="stable")[:cap])

    def _draw_gaussians(self) -> None:
        d, idx = self.data, self._splat_subset()
        r2 = (d.radius[idx] ** 2).astype(np.float32)
        cov = np.eye(3, dtype=np.float32)[None] * r2[:, None, None]                    # [n, 3, 3] isotropic
        visible = self._splats.visible if self._splats is not None else True
        self._splats = self.server.scene.add_gaussian_splats("/gaussians", visible=visible, centers=d.means[idx], covariances=cov,
                                              rgbs=self.gaussian_colours(self.state.colour_by)[idx],
                                              opacities=d.opacity[idx, None])

    def _draw_scene(self) -> None:
        d, sc, v = self.data, self.server.scene, self.view
        self._draw_gaussians()
        # trajectory (camera centres) and keyframe frustums
        ok = np.isfinite(d.c2w).all(axis=(1, 2))
        pos = d.c2w[ok][:, :3, 3]
        if len(pos) >= 2:
            seg = np.stack([pos[:-1], pos[1:]], axis=1).astype(np.float32)                # [S, 2, 3]
            sc.add_line_segments("/trajectory", points=seg, colors=(255, 60, 60), line_width=2.0)
        intr = d.intrinsics
        fov = 2 * np.arctan2(intr["height"] / 2, intr["fy"])
        for f in d.keyframes[::int(v.frustum_every)]:
            if 0 <= f < len(d.c2w) and np.isfinite(d.c2w[f]).all():
                sc.add_camera_frustum(f"/keyframes/f{int(f):05d}", fov=float(fov), aspect=intr["width"] / intr["height"],
                                      scale=float(v.frustum_scale), thickness=0.005, color=(255, 60, 60),
                                      wxyz=_wxyz(d.c2w[f][:3, :3]), position=d.c2w[f][:3, 3])
        # floor plan: the top-down map as an image lying on the floor (image up = -z, normal = +y)
        gz, gx = d.house.shape
        img = FLOOR_COLOURS[d.house]
        w, h = gx * d.cell_m, gz * d.cell_m
        centre = (d.origin_xz[0] - d.cell_m / 2 + w / 2, d.floor_y - 0.01, d.origin_xz[1] - d.cell_m / 2 + h / 2)
        s = np.sqrt(0.5)
        sc.add_image("/floor_plan", img, render_width=w, render_height=h, wxyz=(s, -s, 0.0, 0.0), position=centre)
        self._draw_entries()

    def _draw_entries(self) -> None:
        import trimesh

        e = self.data.entries
        if e.empty:
            return
        ico = trimesh.creation.icosphere(subdivisions=1, radius=1.0)
        pal = (palette(int(e["coarse"].max()) + 2) * 255).astype(np.uint8)
        h = self._entries = self.server.scene.add_batched_meshes_simple(
            "/memory_entries", vertices=np.asarray(ico.vertices, np.float32), faces=np.asarray(ico.faces, np.uint32),
            batched_wxyzs=np.tile([1.0, 0, 0, 0], (len(e), 1)), batched_positions=e[["x", "y", "z"]].to_numpy(np.float32),
            batched_scales=np.full(len(e), float(self.view.entry_radius_m), np.float32),
            batched_colors=pal[np.clip(e["coarse"].to_numpy(), 0, None)], cast_shadow=False, receive_shadow=False)

        @h.on_click
        def _(event) -> None:
            i = event.instance_index
            if i is None:
                i = self.nearest_entry(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
            self.pick_entry(int(self.data.entries["entry"].iloc[int(i)]))

    def nearest_entry(self, origin: np.ndarray, direction: np.ndarray) -> int:
        """Row of the entry whose centre lies closest to the ray (origin, direction) in front of it."""
        p = self.data.entries[["x", "y", "z"]].to_numpy(np.float64) - origin
        dn = direction / max(float(np.linalg.norm(direction)), 1e-12)
        t = np.clip(p @ dn, 0, None)
        return int(np.argmin(np.linalg.norm(p - t[:, None] * dn, axis=1)))

    # ----------------------------------------------------------------------------- entries
    def _label_bank(self):
        """Texts for nearest labels: the goal set's object categories and text goals' queries (encoded once)."""
        if self._labels is None:
            g = self.data.goals
            cats = sorted({str(c) for c in g.loc[g["modality"] == "object", "category"].dropna()} |
                          {str(c) for c in g.loc[g["modality"] == "object", "query"].dropna()})
            texts = cats or sorted({str(q) for q in g["query"].dropna()})
            emb = np.asarray(self.engine.encoder.encode_text(texts), np.float32) if texts else np.zeros((0, 1), np.float32)
            emb /= np.maximum(np.linalg.norm(emb, axis=1, keepdims=True), 1e-12)
            self._labels = (texts, emb)
        return self._labels

    def entry_info(self, entry: int) -> dict:
        """Id, cluster, size, views and nearest labels of one memory entry (a codebook ``entry`` id)."""
        e = self.data.entries
        rows = np.flatnonzero(e["entry"].to_numpy() == int(entry))
        if not len(rows):
            raise UserError(f"entry {entry} is not a kept memory entry of scene {self.data.scene}")
        r = int(rows[0])
        texts, emb = self._label_bank()
        feat = self.data.entry_features[r]
        labels = []
        if len(texts) and emb.shape[1] == feat.shape[0]:
            sim = emb @ feat
            labels = [(texts[i], float(sim[i])) for i in np.argsort(-sim)[:int(self.view.n_labels)]]
        row = e.iloc[r]
        return {"entry": int(entry), "coarse": int(row["coarse"]), "fine": int(row["fine"]),
                "n_gaussians": int(row["n_gaussians"]), "occupancy": int(row["occupancy"]),
                "xyz": (float(row["x"]), float(row["y"]), float(row["z"])), "labels": labels, "row": r}

    def pick_entry(self, entry: int) -> dict:
        info = self.entry_info(entry)
        self.state.picked_entry = int(entry)
        lab = ", ".join(f"{md_text(t)} ({s:.2f})" for t, s in info["labels"]) or "\\-"
        x, y, z = info["xyz"]
        if self.server is not None:
            crops = mask_crops(self.data.arts, self.data.entry_features[info["row"]], int(self.view.n_thumbnails),
                               int(self.view.thumbnail_px))
            if not crops:
                what = "crops: none (the perceive artifact has no masks)"
            else:
                what = "crops: the perceive masks closest in feature (the per-entry mask association is not stored)"
            self._entry_md.content = (
                f"**entry {info['entry']}** (coarse {info['coarse']}, fine {info['fine']})  \n"
                f"{info['n_gaussians']} Gaussians, seen in {info['occupancy']} views, at ({x:.2f}, {y:.2f}, {z:.2f}) m  \n"
                f"nearest labels: {lab}  \n{what}")
            for i, img in enumerate(self._thumbs):      # no black squares: a missing crop is not shown
                if i < len(crops):
                    img.image, img.label, img.visible = crops[i][0], clean(crops[i][1]), True
                else:
                    img.visible = False
            self.state.crops = [c for c, _ in crops]
            self.server.scene.add_icosphere("/picked_entry", radius=float(self.view.entry_radius_m) * 1.8,
                                            color=(255, 255, 0), position=info["xyz"], opacity=0.6)
        return info

    def pick_top_entry(self) -> dict | None:
        """Show the memory entry behind LagMemo's rank-1 location of the last query (its centroid)."""
        res = self.state.result
        lag = next((m for m in self.engine.methods if m.startswith("lagmemo")), None)
        if res is None or lag is None or self.data.entries.empty or res.top(lag).empty:
            return None
        p = res.top(lag).iloc[0][["x", "y", "z"]].to_numpy(np.float64)
        d = np.linalg.norm(self.data.entries[["x", "y", "z"]].to_numpy(np.float64) - p, axis=1)
        r = int(np.argmin(d))
        if d[r] > 1e-3:          # the autoencoder ablation's locations are cluster centres, not entries
            return None
        entry = int(self.data.entries["entry"].iloc[r])
        if int(self._entry_id.value) == entry:
            return self.pick_entry(entry)
        self._entry_id.value = entry        # its on_update (called synchronously) shows the entry
        return self.entry_info(entry)

    # ----------------------------------------------------------------------------- queries
    def _clear_query(self) -> None:
        for h in self._query_nodes:
            h.remove()
        self._query_nodes = []
        self.state.markers = {}

    def draw_result(self, res: QueryResult) -> None:
        """Numbered top-k markers with scores per method; for goals with ground truth, the true instances
        and their success discs (radius ``eval.success_radius_m`` on the floor)."""
        t0 = time.perf_counter()
        sc, d, v = self.server.scene, self.data, self.view
        with self.server.atomic():
            self._clear_query()
            for mi, m in enumerate(self.engine.methods):
                top, col, drawn = res.top(m), method_colour(m), []
                for _, p in top.iterrows():
                    xyz = (float(p["x"]), float(p["y"]), float(p["z"]))
                    r = int(p["rank"])
                    self._query_nodes.append(sc.add_icosphere(f"/query/{m}/{r}", radius=float(v.marker_radius_m),
                                                              color=col, position=xyz))
                    self._query_nodes.append(sc.add_label(
                        f"/query/{m}/{r}_label", f"{m[0].upper()}{r} {float(p['score']):.2f}",
                        position=(xyz[0], xyz[1] + float(v.marker_radius_m) * (2 + mi), xyz[2])))
                    drawn.append((r, xyz, float(p["score"])))
                self.state.markers[m] = drawn
            ang = np.linspace(0, 2 * np.pi, int(v.disc_segments) + 1)
            for ti, t in enumerate(res.truth):
                self._query_nodes.append(sc.add_icosphere(f"/query/truth/{ti}", radius=float(v.marker_radius_m) * 0.8,
                                                          color=TRUTH_COLOUR, position=tuple(float(c) for c in t)))
                ring = np.stack([t[0] + d.radius_m * np.cos(ang), np.full_like(ang, d.floor_y + 0.02),
                                 t[2] + d.radius_m * np.sin(ang)], axis=1).astype(np.float32)   # [S + 1, 3]
                self._query_nodes.append(sc.add_line_segments(f"/query/truth/{ti}_disc",
                                                              points=np.stack([ring[:-1], ring[1:]], axis=1),
                                                              colors=TRUTH_COLOUR, line_width=3.0))
        self.state.last_draw_ms = (time.perf_counter() - t0) * 1e3

    def result_lines(self, res: QueryResult) -> list[str]:
        """One line per method: hit / miss with the best distance and rank (goals), or the top score (free text)."""
        out = []
        for m in self.engine.methods:
            top = res.top(m)
            best = f"top score {float(top['score'].iloc[0]):.3f}" if len(top) else "no prediction"
            if res.per_goal is None:
                out.append(f"{m}: {best} (free text: no ground truth, so no hit / miss)")
                continue
            pg = res.per_goal[res.per_goal["method"] == m].iloc[0]
            if bool(pg["success"]):
                out.append(f"{m}: HIT at rank {int(pg['best_rank'])} ({float(pg['best_distance_m']):.2f} m, "
                           f"radius {self.data.radius_m:g} m)")
            else:
                dist = float(pg["best_distance_m"])
                out.append(f"{m}: MISS (nearest {dist:.2f} m, radius {self.data.radius_m:g} m)" if np.isfinite(dist)
                           else f"{m}: MISS (no prediction)")
        return out

    def run_query(self, text: str | None = None, goal_id: str | None = None) -> QueryResult:
        """Query (free ``text`` or a ``goal_id`` of the goal set) and draw the result; returns it."""
        with self._lock:
            res = self.engine.query_goal(goal_id) if goal_id else self.engine.query_text(clean(text or ""))
            lines = self.result_lines(res)
            if self.server is not None:
                self.draw_result(res)
                self._result_md.content = (f"**{md_text(res.modality)}: {md_text(res.text)}**  \n" +
                                           "  \n".join(md_text(line) for line in lines) +
                                           f"  \nencode {res.encode_ms:.1f} ms, total {res.total_ms:.1f} ms")
            self.state.result, self.state.lines = res, lines
            self.state.n_queries += 1
            return res

    # ----------------------------------------------------------------------------- navigation
    def select_subtask(self, method: str, episode: int, subtask: int) -> Playback:
        """Load one subtask's playback and draw its static markers (path, numbered candidates, scan points,
        stop pose, target instances) and the agent at step 0."""
        if self.nav is None:
            raise UserError(self.nav_missing)
        pb = self.playback = playback(self.nav, method, episode, subtask)
        self.state.nav = {"method": method, "goal_id": pb.goal_id, "episode": int(episode), "subtask": int(subtask),
                          "step": 0, "n_poses": pb.n_poses, "line": outcome_line(self.nav, pb), "nodes": {}}
        if self.server is not None:
            self._draw_nav_static(pb)
        self.show_step(0)
        return pb

    def _nav_y(self, lift: float = 0.05) -> float:
        return self.data.floor_y + lift

    def _nav_add(self, name: str, handle) -> None:
        self._nav_nodes[name] = handle
        self.state.nav["nodes"][name] = handle

    def _clear_nav(self) -> None:
        for h in self._nav_nodes.values():
            h.remove()
        self._nav_nodes = {}

    def _ground(self, xz: np.ndarray, lift: float) -> np.ndarray:
        """[K, 2] ground (x, z) -> [K, 3] world points just above the floor."""
        xz = np.asarray(xz, np.float64).reshape(-1, 2)
        return np.stack([xz[:, 0], np.full(len(xz), self._nav_y(lift)), xz[:, 1]], axis=1).astype(np.float32)

    def _polyline(self, name: str, xz: np.ndarray, colour, width: float, lift: float):
        p = self._ground(xz, lift)
        if len(p) < 2:
            p = np.concatenate([p, p]) if len(p) else np.zeros((2, 3), np.float32)
        return self.server.scene.add_line_segments(name, points=np.stack([p[:-1], p[1:]], axis=1), colors=colour,
                                                   line_width=width)

    def _draw_nav_static(self, pb: Playback) -> None:
        sc, r = self.server.scene, float(self.view.marker_radius_m)
        g = self.data.goals
        truth = np.zeros((0, 3))
        row = g[g["goal_id"] == pb.goal_id]
        if len(row) and "positions" in g and row["positions"].iloc[0] is not None:
            truth = np.asarray([np.asarray(p, np.float64) for p in row["positions"].iloc[0]]).reshape(-1, 3)
        with self.server.atomic():
            self._clear_nav()
            self._nav_add("path", self._polyline("/nav/path", pb.xz, NAV_COLOURS["path"], 2.0, 0.04))
            for i, c in enumerate(pb.candidates):
                xyz = tuple(float(t) for t in c)
                self._nav_add(f"candidate/{i + 1}", sc.add_icosphere(f"/nav/candidate/{i + 1}", radius=r,
                                                                     color=NAV_COLOURS["candidate"], position=xyz))
                self._nav_add(f"candidate/{i + 1}_label", sc.add_label(f"/nav/candidate/{i + 1}_label", f"C{i + 1}",
                                                                       position=(xyz[0], xyz[1] + 2.5 * r, xyz[2])))
            for i, p in enumerate(self._ground(pb.scan_points, 0.06)):
                self._nav_add(f"scan/{i}", sc.add_icosphere(f"/nav/scan/{i}", radius=0.6 * r, color=NAV_COLOURS["scan"],
                                                            position=tuple(float(t) for t in p)))
            sx, sz, syaw = pb.stop
            self._nav_add("stop", sc.add_box("/nav/stop", color=NAV_COLOURS["stop"], dimensions=(1.5 * r,) * 3,
                                             position=(sx, self._nav_y(0.75 * r), sz)))
            for i, t in enumerate(truth):
                self._nav_add(f"target/{i}", sc.add_icosphere(f"/nav/target/{i}", radius=0.8 * r, color=TRUTH_COLOUR,
                                                              position=tuple(float(c) for c in t)))

    def show_step(self, k: int) -> tuple[float, float, float]:
        """Move the agent marker to pose ``k`` of the selected subtask and redraw the walked trail."""
        pb = self.playback
        if pb is None:
            raise UserError("pick a navigation subtask first")
        k = int(np.clip(int(k), 0, pb.n_poses - 1))
        x, z, yaw = pb.pose(k)
        self.state.nav.update(step=k, agent=(x, z, yaw), trail=pb.trail(k), scans_done=len(pb.scans_done(k)),
                              action=pb.actions[k - 1] if k > 0 else "start", phase=pb.phases[k - 1] if k > 0 else "start")
        if self.server is not None:
            sc, r = self.server.scene, float(self.view.marker_radius_m)
            fwd = np.array([-np.sin(np.radians(yaw)), -np.cos(np.radians(yaw))])         # yaw 0 faces -z
            with self.server.atomic():
                self._nav_add("agent", sc.add_icosphere("/nav/agent", radius=r, color=NAV_COLOURS["agent"],
                                                        position=(x, self._nav_y(r), z)))
                self._nav_add("heading", self._polyline("/nav/heading", np.array([[x, z], [x, z] + 3 * r * fwd]),
                                                        NAV_COLOURS["agent"], 4.0, r))
                self._nav_add("trail", self._polyline("/nav/trail", pb.trail(k), NAV_COLOURS["trail"], 4.0, 0.05))
            if getattr(self, "_nav_md", None) is not None:
                self._nav_md.content = (f"{md_text(self.state.nav['line'])}  \nstep {k} / {pb.n_poses - 1}: "
                                        f"{md_text(self.state.nav['action'])} ({md_text(self.state.nav['phase'])})")
        return x, z, yaw

    def play(self, fps: float | None = None) -> None:
        """Step the agent from the current step to the end in a background thread (``view.nav_fps``)."""
        if self.playback is None:
            return
        self._play_stop.set()
        stop = self._play_stop = threading.Event()
        dt = 1.0 / max(float(fps or self.view.nav_fps), 1e-3)

        def run() -> None:
            k = int(self.state.nav.get("step", 0))
            if k >= self.playback.n_poses - 1:
                k = -1
            while not stop.is_set() and k < self.playback.n_poses - 1:
                k += 1
                if getattr(self, "_nav_step", None) is not None:
                    self._nav_step.value = k            # its on_update draws the step
                else:
                    self.show_step(k)
                time.sleep(dt)

        threading.Thread(target=run, daemon=True).start()

    def _build_nav_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Navigation"):
            if self.nav is None or self.nav.subtasks.empty:
                self._nav_md = gui.add_markdown(md_text(self.nav_missing or "the navigate artifact has no subtasks"))
                return
            n = self.nav
            methods = [m for m in n.methods if m in set(n.subtasks["method"])]
            self._nav_method = gui.add_dropdown("method", options=[clean(m) for m in methods], initial_value=clean(methods[0]))
            eps = [str(e) for e in n.episodes(methods[0])]
            self._nav_episode = gui.add_dropdown("episode", options=eps, initial_value=eps[0])
            subs = [str(t) for t in n.subtask_ids(methods[0], int(eps[0]))]
            self._nav_subtask = gui.add_dropdown("subtask", options=subs, initial_value=subs[0])
            self._nav_step = gui.add_slider("step", min=0, max=1, step=1, initial_value=0)
            play, pause = gui.add_button("Play"), gui.add_button("Pause")
            self._nav_md = gui.add_markdown("\\-")

        def load() -> None:
            pb = self.select_subtask(str(self._nav_method.value), int(self._nav_episode.value), int(self._nav_subtask.value))
            self._nav_step.max = max(pb.n_poses - 1, 1)
            self._nav_step.value = 0

        def method_changed() -> None:
            e = [str(x) for x in n.episodes(str(self._nav_method.value))]
            self._nav_episode.options = e
            if self._nav_episode.value not in e:
                self._nav_episode.value = e[0]
            self._nav_subtask_options()
            load()

        def episode_changed() -> None:
            self._nav_subtask_options()
            load()

        nav_md = self._nav_md
        self._nav_method.on_update(lambda event: self._safe(method_changed, nav_md))
        self._nav_episode.on_update(lambda event: self._safe(episode_changed, nav_md))
        self._nav_subtask.on_update(lambda event: self._safe(load, nav_md))
        self._nav_step.on_update(lambda event: self._safe(
            lambda: self.show_step(int(self._nav_step.value)) if self.playback is not None else None, nav_md))
        play.on_click(lambda event: self._safe(self.play, nav_md))
        pause.on_click(lambda event: self._play_stop.set())
        self._safe(load, nav_md)

    def _nav_subtask_options(self) -> None:
        s = [str(t) for t in self.nav.subtask_ids(str(self._nav_method.value), int(self._nav_episode.value))]
        self._nav_subtask.options = s
        if self._nav_subtask.value not in s:
            self._nav_subtask.value = s[0]

    # ----------------------------------------------------------------------------- GUI
    def _goal_choices(self) -> list[str]:
        g = self.data.goals
        out = []
        for _, r in g.iterrows():
            q = "image" if r["modality"] == "image" else clean(r["query"])[:40]
            out.append(clean(f"{r['goal_id']} | {r['modality']} | {q}"))
        return out

    def _build_gui(self) -> None:
        gui, d = self.server.gui, self.data
        gui.add_markdown(f"**LagMemo viewer: {md_text(d.scene)}**  \n{d.n} Gaussians, {len(d.entries)} memory entries, "
                         f"{len(d.keyframes)} keyframes, {len(d.goals)} goals  \n"
                         f"markers: orange L<rank> = LagMemo, blue V<rank> = VLMaps (with scores); green = true "
                         f"instances and their {d.radius_m:g} m success discs; red = trajectory and keyframes")
        with gui.add_folder("Query"):
            self._text = gui.add_text("query", initial_value="")
            run_text = gui.add_button("Run text query")
            choices = self._goal_choices() or ["(no goals)"]
            self._goal = gui.add_dropdown("goal", options=choices, initial_value=choices[0])
            run_goal = gui.add_button("Run goal")
            self._goal_img = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="goal image", visible=False)
            self._result_md = gui.add_markdown("type a query or pick a goal")

        def run_goal_query() -> None:
            if d.goals.empty:
                return
            gid = self._goal.value.split(" | ")[0]
            img = self.engine.goal_image(gid)
            self._goal_img.visible = img is not None
            if img is not None:
                self._goal_img.image = img
            self.run_query(goal_id=gid)

        @run_text.on_click
        def _(event) -> None:
            if self._safe(lambda: self.run_query(text=self._text.value)):
                self._safe(self.pick_top_entry, self._entry_md)

        @run_goal.on_click
        def _(event) -> None:
            if self._safe(run_goal_query):
                self._safe(self.pick_top_entry, self._entry_md)

        with gui.add_folder("Gaussians"):
            colour = gui.add_dropdown("colour by", options=["rgb", "coarse", "fine"], initial_value="rgb")
            show = gui.add_checkbox("show splats", initial_value=True)
            show_entries = gui.add_checkbox("show memory entries", initial_value=True)

        def recolour() -> None:
            self.state.colour_by = str(colour.value)
            self._draw_gaussians()

        def show_splats() -> None:
            self._splats.visible = bool(show.value)

        def show_memory_entries() -> None:
            if self._entries is not None:
                self._entries.visible = bool(show_entries.value)

        colour.on_update(lambda event: self._safe(recolour))
        show.on_update(lambda event: self._safe(show_splats))
        show_entries.on_update(lambda event: self._safe(show_memory_entries))

        with gui.add_folder("Memory entry"):
            first = int(d.entries["entry"].iloc[0]) if len(d.entries) else 0
            self._entry_id = gui.add_number("entry id", initial_value=first, step=1)
            self._entry_md = gui.add_markdown("click an entry (sphere) or type its id")
            self._thumbs = [gui.add_image(np.zeros((int(self.view.thumbnail_px),) * 2 + (3,), np.uint8), label="",
                                          visible=False) for _ in range(int(self.view.n_thumbnails))]

        @self._entry_id.on_update
        def _(event) -> None:
            self._safe(lambda: self.pick_entry(int(self._entry_id.value)), self._entry_md)

        if len(d.entries):            # the panel opens on this entry: show it (its crops) now, not after a click
            self._safe(lambda: self.pick_entry(first), self._entry_md)
        else:
            self._entry_md.content = "this memory has no kept entries"
        self._build_nav_gui()

    def _safe(self, fn, panel=None) -> bool:
        """Run a GUI callback: any exception becomes one line in ``panel`` (default: the query result panel),
        never a traceback, and the server stays up. True if ``fn`` returned without raising."""
        try:
            fn()
            return True
        except Exception as e:  # a panel callback must never take the viewer down
            msg = one_line(e)
            if not isinstance(e, UserError):
                log.warning("viewer callback failed: %s", clean(msg))
            target = panel if panel is not None else getattr(self, "_result_md", None)
            if target is not None:
                target.content = f"error: {md_text(msg)}"
            return False


def open_viewer(cfg, overrides: list[str] | None = None) -> Viewer:
    """Resolve, read and index the scene's artifacts (no server yet); UserError when any is missing."""
    from pipeline.viewer.config import validate_view

    validate_view(cfg.view)
    arts = resolve_artifacts(cfg, overrides)
    data = load_scene(cfg, arts)
    engine = QueryEngine(cfg, arts, data.goals, data.top_k, data.radius_m)
    nav, missing = open_navigation(cfg, overrides)
    return Viewer(cfg, data, engine, nav, missing)


def open_navigation(cfg, overrides: list[str] | None = None) -> tuple[NavData | None, str]:
    """(NavData, "") when the navigate artifact exists at the current keys, else (None, the line naming the
    command that makes it). Navigation is optional: its absence is not an error."""
    from pipeline.viewer.nav import load_navigation, nav_command, resolve_navigation

    arts, why = resolve_navigation(cfg)
    if arts is None:
        return None, f"{why}; make it with `{nav_command(cfg, overrides)}`"
    return load_navigation(cfg, arts), ""


def serve(cfg, overrides: list[str] | None = None) -> None:
    """``python -m pipeline view``: open, start, print the URL, serve until Ctrl-C (or ``view.serve_seconds``)."""
    t0 = time.perf_counter()
    viewer = open_viewer(cfg, overrides)
    url = viewer.start()
    where = "every interface (view.share=true)" if bool(cfg.view.share) else "this machine only"
    print(f"viewer for scene {cfg.scene.name}: {url}  (listening on {where}; ready in "
          f"{time.perf_counter() - t0:.1f}s; Ctrl-C stops)", flush=True)
    try:
        limit = float(cfg.view.serve_seconds)
        t1 = time.perf_counter()
        while limit <= 0 or time.perf_counter() - t1 < limit:
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("viewer stopped", flush=True)
    finally:
        viewer.stop()
