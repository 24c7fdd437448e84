"""The perceive stage through the runner, on a hand-made explore artifact."""

import numpy as np
import pyarrow as pa
import pytest

from pipeline.errors import UserError
from pipeline.perception import pixel_features, table_features
from pipeline.runner import Stage, StageSpec, compose, run_target
from stages import perceive
from tests.perception import synth


def fake_explore(ctx):
    rgb, d, inst = zip(*[synth.frame() for _ in range(3)])
    arrays = {"rgb": np.stack(rgb), "depth": np.stack(d).astype(np.float16)}
    if ctx.cfg.scene.kind == "procedural":
        arrays["instance"] = np.stack(inst)
        ctx.out.write_table("instances", synth.instances())
    ctx.out.write_arrays("frames", arrays)
    ctx.out.attrs["intrinsics"] = {"width": 80, "height": 60, "fx": 48.5, "fy": 48.5, "cx": 39.5, "cy": 29.5}
    return {}


REGISTRY = {"explore": Stage(StageSpec("explore", 1, (), ("scene",)), fake_explore),
            "perceive": Stage(perceive.SPEC, perceive.run)}


def cfg(tmp_path, *over):
    # the gt-fed sim path (perception=sim) with two previews: the fake explore has an instance buffer
    return compose(["scene=demo", "perception=sim", "perception.preview.n_frames=2", f"paths.artifacts={tmp_path}",
                    "runtime.progress=false", *over])


def test_stage_writes_the_contract(tmp_path):
    art = run_target(cfg(tmp_path), "perceive", registry=REGISTRY, report=lambda m: None)["perceive"]
    z = art.zarr("masks")
    labels, frames = z["labels"][:], z["frames"][:]
    assert labels.shape == (3, 60, 80) and labels.dtype == np.int16 and frames.dtype == np.int32
    np.testing.assert_array_equal(frames, [0, 1, 2])
    t = art.arrow("masks")
    assert t.schema.field("feature").type == pa.list_(pa.float16(), 384)
    assert t.schema.field("bbox").type == pa.list_(pa.int32(), 4)
    assert art.attrs["dim"] == 384 and art.attrs["encoder"] == "sim_vlm" and art.attrs["segmenter"] == "sim"
    assert art.attrs["counts"]["frames_processed"] == 3
    df = art.table("masks")
    f0 = table_features(df[df.frame == 0])
    pf = pixel_features(labels[0], f0)
    assert pf.shape == (60, 80, 384) and (pf[labels[0] < 0] == 0).all()
    assert len(art.attrs["previews"]) == 2
    for name in art.attrs["previews"]:
        assert art.file(name).stat().st_size > 0
    again = run_target(cfg(tmp_path), "perceive", registry=REGISTRY, report=lambda m: None)["perceive"]
    assert again.key == art.key                               # cached


def test_recorded_scene_with_sim_backends_is_a_user_error(tmp_path):
    with pytest.raises(UserError, match="instance buffer"):
        run_target(cfg(tmp_path, "scene.kind=goat_core"), "perceive", registry=REGISTRY, report=lambda m: None)


def test_same_config_same_artifact_bytes(tmp_path):
    a = run_target(cfg(tmp_path / "a"), "perceive", registry=REGISTRY, report=lambda m: None)["perceive"]
    b = run_target(cfg(tmp_path / "b"), "perceive", registry=REGISTRY, report=lambda m: None)["perceive"]
    assert a.key == b.key
    assert a.arrow("masks").equals(b.arrow("masks"))
    np.testing.assert_array_equal(a.zarr("masks")["labels"][:], b.zarr("masks")["labels"][:])
    c = run_target(cfg(tmp_path / "c", "perception.seed=1"), "perceive", registry=REGISTRY,
                   report=lambda m: None)["perceive"]
    assert c.key != a.key and not c.arrow("masks").column("feature").equals(a.arrow("masks").column("feature"))
