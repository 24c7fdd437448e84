"""The object-hypothesis verifier on hand-made frames: gating, visibility, fusion, distractors, the memory
term, the goal picture's central object, and the agent moving to see a hidden candidate."""

import numpy as np
import pytest
from omegaconf import OmegaConf

from pipeline.camera import Intrinsics
from pipeline.nav.config import VerifyConfig
from pipeline.nav.planner import StuckMonitor
from pipeline.nav.policy import Navigator, SubtaskOutcome
from pipeline.nav.sim import AgentView, Observation
from pipeline.nav.verify import GoalQuery, Hypothesis, ObjectVerifier, central_mask

from tests.nav.helpers import GridSim, empty_map, nav_cfg, world

E = np.eye(4, dtype=np.float32)          # unit feature directions e0..e3


def unit(v):
    v = np.asarray(v, np.float32)
    return v / np.linalg.norm(v)


class FakeSegmenter:
    """Always the same label map (the verifier's logic, not the segmenter, is under test)."""

    def __init__(self, labels):
        self.labels = np.asarray(labels, np.int16)

    def segment_with_scores(self, rgb, depth, instance=None):
        return self.labels, np.ones(int(self.labels.max()) + 1, np.float32)

    def segment(self, rgb, depth, instance=None):
        return self.labels


class FakeEncoder:
    """Mask m's feature = ``feats[m]``; names embed to the given vectors."""

    def __init__(self, feats, names=None):
        self.feats = np.asarray(feats, np.float32)
        self.names = names or {}

    def encode_masks(self, rgb, labels, instance=None, depth=None):
        return self.feats

    def encode_text(self, texts):
        return np.stack([self.names[t] for t in texts]) if texts else np.zeros((0, 4), np.float32)


def vcfg(**over):
    c = OmegaConf.structured(VerifyConfig)
    c.distractors = []
    for k, v in over.items():
        OmegaConf.update(c, k, v)
    return c


INTR = Intrinsics(40, 30, 20.0, 20.0, 19.5, 14.5)
C2W = np.eye(4)                          # camera frame = world frame: ground plane (x, z), looking along +z


def two_object_frame():
    """Mask 0 in the centre columns at 2.5 m (straight ahead); mask 1 at the right edge at 2.0 m, whose
    points lie about 1.6 m to the side (x = (u - cx) / fx * z)."""
    labels = np.full((30, 40), -1, np.int16)
    depth = np.zeros((30, 40), np.float32)
    labels[:, 15:25], depth[:, 15:25] = 0, 2.5
    labels[:, 33:40], depth[:, 33:40] = 1, 2.0
    return labels, depth


def test_gating_picks_the_object_at_the_candidate_not_the_better_match_beside_it():
    """The right object lies 0.5 m behind the candidate, a wrong one that matches the query better 1.6 m
    beside it: the best-mask frame rule takes the wrong one, the gate keeps only the right one."""
    labels, depth = two_object_frame()
    right, wrong = unit([1.0, 0.3, 0, 0]), unit([1.0, 0, 0, 0])
    v = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([right, wrong]), vcfg(gate_m=0.8, fusion="mean"), INTR)
    goal = GoalQuery("g", "object", E[0])
    rgb = np.zeros((30, 40, 3), np.uint8)
    frame = v._sensor(rgb, depth, goal.embedding, 0.5)              # the frame rule's best mask
    assert frame.pixels[0, 35] and not frame.pixels[0, 20]
    cand = np.array([0.0, 0.0, 2.0])
    fm = v.frame_masks(rgb, depth, C2W)
    assert fm.ok.all() and fm.centres[0] == pytest.approx([0.0, 0.0, 2.5], abs=0.05)
    assert v.gated(fm, cand).tolist() == [0]
    hyp = Hypothesis(cand)
    assert v.observe(hyp, fm, goal, "face") and hyp.n_views == 1
    assert np.allclose(hyp.features[0], right) and hyp.sources == ["face"]
    assert np.median(hyp.footprint_xz()[:, 1]) == pytest.approx(2.5)     # the walk-to target: the right object
    assert v.onsite_score(hyp, goal) == pytest.approx(float(right @ E[0]), abs=1e-6)
    # a wider gate admits the wrong object, which then wins the frame
    wide = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([right, wrong]), vcfg(gate_m=2.0), INTR)
    h2 = Hypothesis(cand)
    wide.observe(h2, wide.frame_masks(rgb, depth, C2W), goal)
    assert np.allclose(h2.features[0], wrong)
    # pick=nearest takes the mask nearest to the candidate even then
    near = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([right, wrong]), vcfg(gate_m=2.0, pick="nearest"), INTR)
    h3 = Hypothesis(cand)
    near.observe(h3, near.frame_masks(rgb, depth, C2W), goal)
    assert np.allclose(h3.features[0], right)


def test_gated_frame_rule_scores_only_the_object_at_the_candidate():
    """Frame rule with ``frame_gate``: the same raw cosine and threshold as the best-mask rule, but only over
    the masks within gate_m of the candidate; the points returned are that object's (the walk-to target)."""
    labels, depth = two_object_frame()
    right, wrong = unit([1.0, 0.3, 0, 0]), unit([1.0, 0, 0, 0])
    v = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([right, wrong]), vcfg(gate_m=0.8, text_threshold=0.9), INTR)
    goal = GoalQuery("g", "object", E[0])
    rgb = np.zeros((30, 40, 3), np.uint8)
    plain = v.check(rgb, depth, goal)
    assert plain.accepted and plain.score == pytest.approx(1.0) and plain.pixels[0, 35]     # the wrong object
    verdict, pts = v.check_gated(rgb, depth, C2W, goal, np.array([0.0, 0.0, 2.0]))
    assert verdict.score == pytest.approx(float(right @ E[0]), abs=1e-6) and verdict.accepted   # 0.958 >= 0.9
    assert np.median(pts[:, 2]) == pytest.approx(2.5) and np.abs(pts[:, 0]).max() < 0.6      # columns 15-24 at 2.5 m
    strict = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([right, wrong]), vcfg(gate_m=0.8, text_threshold=0.97), INTR)
    assert not strict.check_gated(rgb, depth, C2W, goal, np.array([0.0, 0.0, 2.0]))[0].accepted
    none, pts = v.check_gated(rgb, depth, C2W, goal, np.array([-3.0, 0.0, 6.0]))       # nothing near it
    assert not none.accepted and pts.shape == (0, 3)


class GateScriptVerifier:
    """The frame rule's two checks, scripted: the ungated best mask never passes; the gated one passes
    with points at ``obj``."""

    def __init__(self, obj):
        self.obj, self.gated_calls, self.plain_calls = np.asarray(obj, float), 0, 0

    def check(self, rgb, depth, goal, rank=1):
        from pipeline.nav.verify import Verdict
        self.plain_calls += 1
        return Verdict(False, 0.0, None)

    def check_gated(self, rgb, depth, c2w, goal, xyz, rank=1):
        from pipeline.nav.verify import Verdict
        self.gated_calls += 1
        assert np.allclose(xyz, [3.0, 0.5, 3.0])                   # gated on the candidate being scanned
        return Verdict(True, 0.9, None), np.repeat(self.obj[None], 5, axis=0)


@pytest.mark.parametrize("gate", [True, False])
def test_frame_rule_scan_uses_the_gate_and_walks_to_the_gated_object(gate):
    from tests.nav.helpers import GridSim, cell_xz

    free = world((80, 80))
    sim = GridSim(free)
    sim.reset(*cell_xz(40, 10), 0.0)
    cfg = nav_cfg(**{"verify.rule": "frame", "verify.frame_gate": gate, "max_steps": 120})
    v = GateScriptVerifier([3.3, 0.5, 3.4])
    nav = Navigator(AgentView(sim), empty_map(free.shape, cfg), cfg, v, 30.0)
    nav.observe_and_map()
    nav._frontier = lambda goal: setattr(nav.out, "outcome", "no_frontier")
    out = nav.run(GoalQuery("g", "object", E[0]), np.array([[3.0, 0.5, 3.0]]), True)
    if gate:
        assert out.outcome == "verified" and out.accepted_rank == 1 and v.plain_calls == 0 and v.gated_calls == 1
        assert out.accepted_xz == pytest.approx([3.3, 3.4])
        x, z, _ = sim.pose()
        assert np.hypot(x - 3.3, z - 3.4) <= cfg.stop_near_m + 0.25
    else:
        assert out.outcome == "no_frontier" and out.rejected == [1] and v.gated_calls == 0
        assert v.plain_calls == cfg.scan_turns


class ReturnScriptVerifier:
    """Gated scans that never pass: candidate i's object sits at ``objs[i]`` and scores ``scores[i]``
    (threshold 0.148 + ``step`` x (rank - 1)); the frame facing away from every candidate shows nothing.
    ``ranks`` records the rank each gated check was made for."""

    def __init__(self, objs, scores, step=0.0):
        self.objs, self.scores, self.step, self.ranks = [np.asarray(o, float) for o in objs], list(scores), step, []

    def frame_threshold(self, goal, rank=1):
        return 0.148 + self.step * (rank - 1)

    def check_gated(self, rgb, depth, c2w, goal, xyz, rank=1):
        from pipeline.nav.verify import Verdict
        self.ranks.append(rank)
        i = int(np.argmin([np.hypot(o[0] - xyz[0], o[2] - xyz[2]) for o in self.objs]))
        return Verdict(False, self.scores[i], None), np.repeat(self.objs[i][None], 5, axis=0)


@pytest.mark.parametrize("frame_return, margin, expect", [(True, 0.05, "best_visited"), (True, 0.01, "no_frontier"),
                                                          (False, 0.05, "no_frontier")])
def test_frame_return_goes_back_to_the_best_scanned_candidate(frame_return, margin, expect):
    """Two candidates, both rejected (gated scores 0.13 and 0.10 under the threshold 0.148): with
    ``frame_return`` the agent goes back to the better one (rank 1) when it lies within the floor margin,
    walks to its object and STOPs; below the floor, or without the option, frontier search follows."""
    from tests.nav.helpers import cell_xz

    free = world((80, 80))
    sim = GridSim(free)
    sim.reset(*cell_xz(40, 10), 0.0)
    cfg = nav_cfg(**{"verify.rule": "frame", "verify.frame_gate": True, "verify.frame_return": frame_return,
                     "verify.frame_floor_margin": margin, "max_steps": 200})
    v = ReturnScriptVerifier([[1.5, 0.5, 3.2], [3.0, 0.5, 1.2]], [0.13, 0.10])
    nav = Navigator(AgentView(sim), empty_map(free.shape, cfg), cfg, v, 30.0)
    nav.observe_and_map()
    nav._frontier = lambda goal: setattr(nav.out, "outcome", "no_frontier")
    out = nav.run(GoalQuery("g", "object", E[0]), np.array([[1.5, 0.5, 3.0], [3.0, 0.5, 1.0]]), True)
    assert out.rejected == [1, 2] and out.outcome == expect and out.stopped
    if expect == "best_visited":
        assert out.accepted_rank == 1 and out.accepted_xz == pytest.approx([1.5, 3.2])
        x, z, _ = sim.pose()
        assert np.hypot(x - 1.5, z - 3.2) <= cfg.stop_near_m + 0.25
    else:
        assert out.accepted_rank == -1


@pytest.mark.parametrize("step, expect", [(0.0, "best_visited"), (0.04, "no_frontier")])
def test_frame_return_floor_is_the_raised_threshold_of_the_best_scans_rank(step, expect):
    """The better scan is at rank 2 (0.13 against 0.10 at rank 1): each gated check is made for the rank of
    the candidate scanned, and ``frame_return``'s floor is that rank's threshold minus the margin: 0.098
    without a rank step (0.13 passes), 0.138 with a step of 0.04 (it does not)."""
    from tests.nav.helpers import cell_xz

    free = world((80, 80))
    sim = GridSim(free)
    sim.reset(*cell_xz(40, 10), 0.0)
    cfg = nav_cfg(**{"verify.rule": "frame", "verify.frame_gate": True, "verify.frame_return": True,
                     "verify.frame_floor_margin": 0.05, "max_steps": 200})
    v = ReturnScriptVerifier([[1.5, 0.5, 3.2], [3.0, 0.5, 1.2]], [0.10, 0.13], step=step)
    nav = Navigator(AgentView(sim), empty_map(free.shape, cfg), cfg, v, 30.0)
    nav.observe_and_map()
    nav._frontier = lambda goal: setattr(nav.out, "outcome", "no_frontier")
    out = nav.run(GoalQuery("g", "object", E[0]), np.array([[1.5, 0.5, 3.0], [3.0, 0.5, 1.0]]), True)
    assert out.rejected == [1, 2] and out.outcome == expect
    assert set(v.ranks) == {1, 2} and v.ranks == sorted(v.ranks)          # rank 1's scan first, then rank 2's
    assert out.accepted_rank == (2 if expect == "best_visited" else -1)


def test_frame_rank_step_raises_the_threshold_with_the_memory_rank():
    """Threshold at rank k = the modality's threshold + step x (k - 1), for the gated and the plain check
    alike: the right object scores 0.958 against a threshold of 0.9 and a step of 0.05, so it passes at
    ranks 1 and 2 (0.90, 0.95) and fails at rank 3 (1.00); the step is per modality."""
    labels, depth = two_object_frame()
    right = unit([1.0, 0.3, 0, 0])
    v = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([right, right]), vcfg(
        gate_m=0.8, text_threshold=0.9, image_threshold=0.5, **{"frame_rank_step.object": 0.05}), INTR)
    goal, rgb, at = GoalQuery("g", "object", E[0]), np.zeros((30, 40, 3), np.uint8), np.array([0.0, 0.0, 2.0])
    assert [v.frame_threshold(goal, k) for k in (1, 2, 3)] == pytest.approx([0.90, 0.95, 1.00])
    assert v.frame_threshold(GoalQuery("i", "image", E[0]), 3) == pytest.approx(0.5)    # image step 0
    assert [v.check_gated(rgb, depth, C2W, goal, at, k)[0].accepted for k in (1, 2, 3)] == [True, True, False]
    assert [v.check(rgb, depth, goal, k).accepted for k in (1, 2, 3)] == [True, True, False]
    assert v.check(rgb, depth, goal).accepted                            # frontier / calibration: rank 1


def test_visible_needs_the_candidate_in_the_image_in_front_and_not_occluded():
    labels, depth = two_object_frame()
    v = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([E[0], E[1]]), vcfg(occlusion_tol_m=0.5), INTR)
    assert v.visible([0.0, 0.0, 2.0], depth, C2W)            # depth there 2.5: the surface behind it
    assert v.visible([0.0, 0.0, 2.9], depth, C2W)            # 0.4 m behind the surface: within the tolerance
    assert not v.visible([0.0, 0.0, 3.2], depth, C2W)        # 0.7 m behind it: occluded
    assert not v.visible([0.0, 0.0, -2.0], depth, C2W)       # behind the camera
    assert not v.visible([5.0, 0.0, 2.0], depth, C2W)        # outside the image
    assert not v.visible([-0.8, 0.0, 2.0], depth, C2W)       # in the image (u = 11.5) but no valid depth there
    far = v.cfg.max_depth_m + v.cfg.gate_m + 0.5
    assert not v.visible([0.0, 0.0, far], np.full((30, 40), far + 1, np.float32), C2W)   # too far to verify


def test_fusion_and_distractor_relative_score():
    """Two views e0 +- e1 of one object; the distractor name is e1. Each view alone scores
    cos 0.707 - its best distractor cosine; the fused mean feature is e0 (score 1)."""
    a, b = unit([1, 1, 0, 0]), unit([1, -1, 0, 0])
    names = {"chair": E[1], "goalword": E[0]}
    cfg = vcfg(distractors=["chair", "goalword"], same_label_cos=0.9, fusion="mean")
    v = ObjectVerifier(FakeSegmenter(np.zeros((30, 40))), FakeEncoder([a], names), cfg, INTR)
    goal = GoalQuery("g", "object", E[0])
    gv = v.goal_vectors(goal)
    assert len(gv.distractors) == 1 and np.allclose(gv.distractors[0], E[1])   # the goal's own name is dropped
    s = 2 ** -0.5
    assert v.score_feature(a, gv) == pytest.approx(s - s, abs=1e-6)
    assert v.score_feature(b, gv) == pytest.approx(s + s, abs=1e-6)
    hyp = Hypothesis([0, 0, 2], memory_score=-0.2)
    hyp.add(a, np.zeros((1, 3)), float(v.score_feature(a, gv)))
    hyp.add(b, np.zeros((1, 3)), float(v.score_feature(b, gv)))
    assert v.onsite_score(hyp, goal) == pytest.approx(1.0, abs=1e-6)
    v2 = ObjectVerifier(v.segmenter, v.encoder, vcfg(distractors=["chair", "goalword"], same_label_cos=0.9,
                                                     fusion="score_mean"), INTR)
    assert v2.onsite_score(hyp, goal) == pytest.approx(s, abs=1e-6)
    # the memory term: combined = on-site + memory_weight x (score - the list's best)
    v3 = ObjectVerifier(v.segmenter, v.encoder, vcfg(distractors=["chair", "goalword"], same_label_cos=0.9,
                                                     fusion="mean", memory_weight=0.5), INTR)
    assert v3.combined_score(hyp, goal) == pytest.approx(1.0 - 0.1, abs=1e-6)
    assert v.combined_score(Hypothesis([0, 0, 2]), goal) == float("-inf")     # no view: never accepted
    # per-modality weights and thresholds
    im = v.goal_vectors(GoalQuery("i", "image", E[0]))
    assert im.distractor_weight == VerifyConfig().distractor_weight.image and im.threshold == VerifyConfig().accept.image


def test_central_mask_of_a_goal_picture():
    lab = np.full((30, 40), -1, np.int16)
    lab[10:20, 15:25] = 1                 # the centre object
    lab[0:30, 0:5] = 0                    # a large mask at the edge
    assert central_mask(lab, 0.01) == 1
    assert central_mask(lab, 0.09) == 0   # the centre mask (100 px = 8 %) is too small: the only large one
    lab2 = lab.copy()
    lab2[14:16, 19:21] = -1               # a hole at the centre pixel: the mask nearest the centre
    assert central_mask(lab2, 0.01) == 1
    assert central_mask(np.full((30, 40), -1, np.int16), 0.01) == -1


def test_image_goal_central_object_query():
    """image_query=central compares with the embedding of the goal picture's central mask."""
    lab = np.full((30, 40), -1, np.int16)
    lab[10:20, 15:25] = 0
    lab[:, :5] = 1
    enc = FakeEncoder([E[2], E[3]])
    goal = GoalQuery("i", "image", E[0], np.zeros((30, 40, 3), np.uint8))
    c = ObjectVerifier(FakeSegmenter(lab), enc, vcfg(image_query="central"), INTR).goal_vectors(goal)
    assert np.allclose(c.query, E[2])
    m = ObjectVerifier(FakeSegmenter(lab), enc, vcfg(image_query="mean"), INTR).goal_vectors(goal)
    assert np.allclose(m.query, unit(E[0] + E[2]))
    w = ObjectVerifier(FakeSegmenter(lab), enc, vcfg(image_query="whole"), INTR).goal_vectors(goal)
    assert np.allclose(w.query, E[0])


# -- the agent moves to see a candidate hidden from its approach cell -----------------------------------

class LineOfSightSim(GridSim):
    """A grid world whose depth shows the target point when the true walls leave a line of sight to it
    (the whole frame at the target's z-depth + 5 cm), and no valid depth otherwise."""

    def __init__(self, free, target_xyz):
        super().__init__(free)
        self.target = np.asarray(target_xyz, float)

    def clear(self, x, z):
        tx, tz = self.target[0], self.target[2]
        t = np.linspace(0, 1, 200)
        r, c = self.grid.to_cell(x + (tx - x) * t, z + (tz - z) * t)
        return bool(self.navigable[r, c].all())

    def observe(self):
        from pipeline.camera import project

        s = self.agent.state
        c2w = s.c2w(self.camera_height_m)
        _, zc = project(self.target[None], self.intrinsics, c2w)
        d = float(zc[0]) + 0.05 if self.clear(s.x, s.z) and zc[0] > 0 else 0.0
        return Observation(np.zeros((6, 8, 3), np.uint8), np.full((6, 8), d, np.float32), c2w,
                           np.full((6, 8), -1, np.int32))


def test_candidate_hidden_from_the_approach_cell_the_agent_moves_to_see_it():
    free = world((60, 60))
    free[30, 5:46] = False                        # a wall at z = 1.5 m from x = 0.25 to 2.25 m
    target = np.array([1.0, 0.5, 2.0])            # behind the wall
    sim = LineOfSightSim(free, target)
    sim.reset(1.0, 1.0, 0.0)
    assert not sim.clear(1.0, 1.0)
    cfg = nav_cfg(**{"verify.edge_margin_px": 0.0, "verify.look_turns": 0})
    cfg.verify.distractors = []
    navmap = empty_map(free.shape, cfg, occupied=~free)
    v = ObjectVerifier(FakeSegmenter(np.zeros((6, 8))), FakeEncoder([E[0]]), cfg.verify, sim.intrinsics)
    nav = Navigator(AgentView(sim), navmap, cfg, v, 30.0)
    nav.out, nav.queue, nav.stuck = SubtaskOutcome(), [], StuckMonitor(cfg.planner, 30.0)
    nav.observe_and_map()
    hyp = Hypothesis(target)
    nav._inspect(hyp, GoalQuery("g", "object", E[0]), 1)
    x, z, _ = sim.pose()
    assert sim.clear(x, z) and np.hypot(x - 1.0, z - 2.0) <= cfg.verify.reposition_m + 0.05
    assert any(e[6] == "reposition" for e in nav.out.log)
    assert hyp.n_views >= 1 and hyp.sources[-1] == "face"
    assert False in hyp.frames.values()           # the frames from the approach cell did not see it
    # the view's points lie at the target (a plane at its depth, seen within the facing tolerance)
    assert np.hypot(*(np.median(hyp.footprint_xz(), axis=0) - target[[0, 2]])) < cfg.verify.gate_m


# -- deciding across candidates ---------------------------------------------------------------------------

class ScriptedVerifier:
    """Combined score per candidate rank from a script; every inspection adds one view at the candidate."""

    def __init__(self, by_rank, threshold=0.5):
        self.by_rank, self.thr = by_rank, threshold

    def threshold(self, goal):
        return self.thr

    def combined_score(self, hyp, goal):
        return self.by_rank[hyp.rank]

    def visible(self, *a):
        return False


def scripted_navigator(scores, **over):
    from tests.nav.helpers import cell_xz

    free = world((80, 80))
    sim = GridSim(free)
    sim.reset(*cell_xz(40, 10), 0.0)
    cfg = nav_cfg(**{"verify.rule": "hypothesis", **over})        # the object-hypothesis policy under test
    nav = Navigator(AgentView(sim), empty_map(free.shape, cfg), cfg, ScriptedVerifier(scores), 30.0)
    nav.observe_and_map()

    def inspect(hyp, goal, rank):
        hyp.rank = rank
        hyp.add(E[0], np.array([[hyp.xyz[0] + 0.3, 0.5, hyp.xyz[2]]]), 0.0, "face")
        nav.out.scanned.append(rank)

    nav._inspect = inspect
    cands = np.array([[1.0, 0.5, 3.0], [3.0, 0.5, 3.0], [3.0, 0.5, 1.0]])
    return nav, sim, cands


def test_candidates_visited_in_memory_order_first_pass_accepted_and_walked_to():
    nav, sim, cands = scripted_navigator({1: 0.2, 2: 0.7, 3: 0.9})
    out = nav.run(GoalQuery("g", "object", E[0]), cands, True, scores=np.array([0.3, 0.2, 0.1]))
    assert out.outcome == "verified" and out.accepted_rank == 2
    assert out.scanned == [1, 2] and out.rejected == [1]          # rank 3 never visited
    assert [v[0] for v in out.visited] == [1.0, 2.0] and out.visited[1][1] == pytest.approx(0.7)
    x, z, _ = sim.pose()                                          # stopped next to the object's points
    assert np.hypot(x - 3.3, z - 3.0) <= nav.cfg.stop_near_m + 0.25
    assert out.accepted_xz == pytest.approx([3.3, 3.0])


def test_no_candidate_passes_the_best_visited_one_within_the_floor_is_taken():
    nav, sim, cands = scripted_navigator({1: 0.2, 2: 0.46, 3: 0.4}, **{"verify.floor_margin": 0.05})
    out = nav.run(GoalQuery("g", "object", E[0]), cands, True)
    assert out.outcome == "best_visited" and out.accepted_rank == 2 and out.rejected == [1, 2, 3]
    x, z, _ = sim.pose()
    assert np.hypot(x - 3.3, z - 3.0) <= nav.cfg.stop_near_m + 0.25
    # below the floor: no candidate is taken, frontier search follows
    nav2, _, _ = scripted_navigator({1: 0.2, 2: 0.44, 3: 0.4}, **{"verify.floor_margin": 0.05, "max_steps": 80})
    nav2._frontier = lambda goal: setattr(nav2.out, "outcome", "no_frontier")
    out2 = nav2.run(GoalQuery("g", "object", E[0]), cands, True)
    assert out2.outcome == "no_frontier" and out2.accepted_rank == -1


def test_budget_return_walks_back_to_the_best_visited_object_instead_of_a_forced_end():
    """No candidate passes (threshold 0.5, no floor); rank 2 scores best. With 20 steps the agent visits
    ranks 1 and 2 and sets off for rank 3: without the guard the budget ends the subtask on the way (a
    forced end); with it the agent turns back to rank 2's object and issues STOP within the budget."""
    scores = {1: 0.2, 2: 0.4, 3: 0.3}
    goal = GoalQuery("g", "object", E[0])
    over = {"verify.floor_margin": 0.0, "max_steps": 20, "verify.return_margin_steps": 2}
    nav, sim, cands = scripted_navigator(scores, **over)
    out = nav.run(goal, cands, True)
    assert out.outcome == "budget" and not out.stopped and out.steps == 20 and out.scanned == [1, 2]
    nav, sim, cands = scripted_navigator(scores, **over, **{"verify.budget_return": True})
    out = nav.run(goal, cands, True)
    assert out.outcome == "budget_best" and out.stopped and out.accepted_rank == 2 and out.steps <= 20
    assert out.log[-1][4] == "stop" and nav.fallback is None
    x, z, _ = sim.pose()                                           # next to rank 2's object points (3.3, 3.0)
    assert np.hypot(x - 3.3, z - 3.0) <= nav.cfg.stop_near_m + 0.25
    # a budget too short for the walk back still ends in a forced end, not in a stop somewhere else
    nav, _, cands = scripted_navigator(scores, **{**over, "max_steps": 18, "verify.budget_return": True})
    out = nav.run(goal, cands, True)
    assert out.outcome == "budget" and not out.stopped
    # with a long budget the guard never fires: every candidate is visited as without it
    nav, _, cands = scripted_navigator(scores, **{**over, "max_steps": 200, "verify.budget_return": True})
    nav._frontier = lambda goal: setattr(nav.out, "outcome", "no_frontier")
    out = nav.run(goal, cands, True)
    assert out.outcome == "no_frontier" and out.scanned == [1, 2, 3]


def test_frontier_search_accepts_an_object_only_after_two_gated_views():
    labels, depth = two_object_frame()
    good, bad = unit([1.0, 0.1, 0, 0]), unit([0.0, 1.0, 0, 0])     # mask 0 matches the goal, mask 1 does not
    cfg = nav_cfg(**{"verify.accept.object": 0.5, "verify.frontier_min_views": 2})
    cfg.verify.distractors = []
    v = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([good, bad]), cfg.verify, INTR)
    nav = Navigator(AgentView(GridSim(world((20, 20)))), empty_map((20, 20), cfg), cfg, v, 30.0)
    nav.out = SubtaskOutcome()
    state = {}
    hook = nav._frontier_hypothesis_hook(GoalQuery("g", "object", E[0]), state)
    obs = Observation(np.zeros((30, 40, 3), np.uint8), depth, C2W, np.full((30, 40), -1, np.int32))
    assert hook(obs) is False and "hyp" not in state             # one view is not enough
    assert nav.fallback is None                                  # budget_return off: no fallback is kept
    assert hook(obs) is True
    h = state["hyp"]
    assert h.n_views == 2 and h.sources == ["frontier", "frontier"]
    assert h.xyz[[0, 2]] == pytest.approx([0.0, 2.5], abs=0.05)   # the matching object, not the other one
    # an object that never passes the threshold is never accepted, however often it is seen
    v2 = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([bad, bad]), cfg.verify, INTR)
    nav.verifier = v2
    hook2 = nav._frontier_hypothesis_hook(GoalQuery("g2", "object", E[0]), {})
    assert not any(hook2(obs) for _ in range(4))


def test_frontier_hypotheses_become_the_budget_fallback():
    """budget_return: an object seen once during frontier search (not yet accepted) is the fallback, rank 0,
    with the way back measured on the agent's map; a better one replaces it, a worse one does not."""
    labels, depth = two_object_frame()
    good, fair = unit([1.0, 0.1, 0, 0]), unit([1.0, 0.9, 0, 0])
    cfg = nav_cfg(**{"verify.accept.object": 0.5, "verify.frontier_min_views": 2, "verify.budget_return": True,
                     "verify.gate_m": 0.8})
    cfg.verify.distractors = []
    obs = Observation(np.zeros((30, 40, 3), np.uint8), depth, C2W, np.full((30, 40), -1, np.int32))
    v = ObjectVerifier(FakeSegmenter(labels), FakeEncoder([fair, good]), cfg.verify, INTR)
    sim = GridSim(world((80, 80)))
    sim.reset(1.0, 1.0, 0.0)
    nav = Navigator(AgentView(sim), empty_map((80, 80), cfg), cfg, v, 30.0)
    nav.out = SubtaskOutcome()
    goal = GoalQuery("g", "object", E[0])
    assert nav._frontier_hypothesis_hook(goal, {})(obs) is False
    fb = nav.fallback
    assert fb is not None and fb.rank == 0 and fb.hyp.n_views == 1
    assert fb.score == pytest.approx(float(good @ E[0]), abs=1e-6)                 # the better of the two masks
    r, c = nav.grid.to_cell(1.0, 1.0)
    assert 0.0 < fb.dist_m[r, c] < np.inf and np.isfinite(nav._return_steps())
    worse = Hypothesis([0.0, 0.0, 2.5])
    worse.add(fair, np.array([[0.0, 0.0, 2.5]]), 0.0)
    nav._offer(worse, 3, 0.1)
    assert nav.fallback is fb                                                     # a lower score does not replace it
