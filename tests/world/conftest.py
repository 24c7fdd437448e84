"""Shared fixtures of the world tests: a small two-room house config."""

import pytest

from pipeline.world.config import ExploreConfig, SceneConfig


def tiny_scene(seed: int = 0) -> SceneConfig:
    """Two rooms, 30 m^2, 80x60 camera (like conf/scene/tiny.yaml)."""
    sc = SceneConfig(name="tiny", seed=seed, n_rooms=2, area_m2=30.0, aspect_max=1.4, wall_objects_per_room=1)
    sc.camera.resolution_scale = 0.125
    sc.goals.camera.resolution_scale = 0.125
    sc.goals.image_tries = 30
    return sc


@pytest.fixture
def scene() -> SceneConfig:
    return tiny_scene()


@pytest.fixture
def explore_cfg() -> ExploreConfig:
    return ExploreConfig()
