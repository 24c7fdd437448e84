"""The verification decision on rendered frames of the tiny house: a known instance vs a different one."""

import numpy as np
import pytest

from pipeline.nav.planner import yaw_towards
from pipeline.nav.verify import GoalQuery, Verifier, orb_keypoints, pixels_to_world
from pipeline.runner import compose


@pytest.fixture(scope="module")
def setup():
    from pipeline.nav.run import build_sim
    from pipeline.perception import build_encoder, build_segmenter

    cfg = compose(["scene=tiny", "perception=fast", "nav=fast"])
    sim = build_sim(cfg.scene, cfg.explore)
    ver = Verifier(build_segmenter(cfg.perception, intrinsics=sim.intrinsics), build_encoder(cfg.perception),
                   cfg.nav.verify)
    return cfg, sim, ver


def _view(sim, inst, dist=1.2, shift=0.0):
    c = inst.center
    rr, cc = np.nonzero(sim.navigable)
    x, z = sim.grid.to_world(rr, cc)
    i = np.nonzero(np.abs(np.hypot(x - c[0], z - c[2]) - dist) < 0.2)[0][0]
    sim.reset(x[i] + shift, z[i], yaw_towards(x[i], z[i], c[0], c[2]))
    return sim.observe()


def _inst(sim, category):
    return next(i for i in sim.house.instances if i.category == category)


def test_orb_image_goal_same_instance_accepted_other_rejected(setup):
    cfg, sim, ver = setup
    a, b = _inst(sim, "kitchen cabinet"), _inst(sim, "stool")
    goal_img = _view(sim, a).rgb                       # the goal picture: a view of the cabinet
    near = _view(sim, a, shift=0.05)                   # the agent 5 cm beside that viewpoint
    other = _view(sim, b)                              # a view of a different instance
    goal = GoalQuery("g_cabinet", "image", np.zeros(384, np.float32), goal_img)
    from omegaconf import OmegaConf

    ver = Verifier(ver.segmenter, ver.encoder, OmegaConf.merge(cfg.nav.verify, {"image_mode": "orb"}))   # the ORB path
    va, vb = ver.check(near.rgb, near.depth, goal), ver.check(other.rgb, other.depth, goal)
    assert va.accepted and va.score >= cfg.nav.verify.orb_min_inliers
    assert not vb.accepted and vb.score < va.score
    # the matched pixels project onto the cabinet (ground plane within its box grown by 0.3 m)
    pts = pixels_to_world(va.pixels, near.depth, near.c2w, sim.intrinsics)
    lo, hi = a.box_min, a.box_max
    inside = (pts[:, 0] > lo[0] - 0.3) & (pts[:, 0] < hi[0] + 0.3) & (pts[:, 2] > lo[2] - 0.3) & (pts[:, 2] < hi[2] + 0.3)
    assert inside.mean() > 0.5


def test_sensor_object_goal_same_instance_accepted_other_rejected(setup):
    """Query embedding = the sensor's own feature of the cabinet's mask in another view: the decision
    (threshold on the best mask's cosine) accepts a frame of the cabinet and rejects one of a stool."""
    from omegaconf import OmegaConf

    cfg, sim, ver = setup
    a, b = _inst(sim, "kitchen cabinet"), _inst(sim, "stool")
    ref = _view(sim, a)
    lab = ver.segmenter.segment(ref.rgb, ref.depth)
    m = int(np.bincount(lab[(ref.instance == a.instance_id) & (lab >= 0)]).argmax())   # test-side ground truth only
    emb = ver.encoder.encode_masks(ref.rgb, lab, depth=ref.depth)[m]
    vcfg = OmegaConf.merge(cfg.nav.verify, {"text_threshold": 0.9})
    v = Verifier(ver.segmenter, ver.encoder, vcfg)
    goal = GoalQuery("g", "object", emb)
    near, other = _view(sim, a, shift=0.05), _view(sim, b)
    va, vb = v.check(near.rgb, near.depth, goal), v.check(other.rgb, other.depth, goal)
    assert va.accepted and not vb.accepted and va.score > vb.score
    # the accepted mask lies mostly on the cabinet
    assert (near.instance[va.pixels] == a.instance_id).mean() > 0.5


def test_orb_keypoints_on_procedural_frames(setup):
    cfg, sim, ver = setup
    counts = [len(orb_keypoints(_view(sim, i).rgb, cfg.nav.verify)[0])
              for i in sim.house.instances if not i.is_structure][:6]
    assert min(counts) > 20


def test_observations_colour_themselves_only_when_looked_at(setup, monkeypatch):
    """The simulator's frames: depth at once, the colour on the first read of ``rgb`` (once), and the same
    pixels as the renderer's eager frame of that pose."""
    import pipeline.world.render as render_mod

    _, sim, _ = setup
    inst = _inst(sim, "stool")
    calls = []
    real = render_mod.texture_factor
    monkeypatch.setattr(render_mod, "texture_factor", lambda *a: calls.append(1) or real(*a))
    obs = _view(sim, inst)
    assert not calls and (obs.depth > 0).any()
    eager = sim.renderer.render(obs.c2w, sim.intrinsics, sim.depth_range)
    assert len(calls) == 1
    np.testing.assert_array_equal(obs.depth, eager.depth)
    np.testing.assert_array_equal(obs.rgb, eager.rgb)
    assert obs.rgb is obs.rgb and len(calls) == 2
