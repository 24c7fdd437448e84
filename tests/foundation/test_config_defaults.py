"""One source of truth: every group's dataclass defaults equal its ``conf/<group>/default.yaml``.

A dataclass default that differs from the YAML default bites whoever builds a config in code
(``PerceptionConfig()``, ``ReconConfig()``) and gets another pipeline than ``make localize`` runs.
"""

import pytest
from omegaconf import OmegaConf

from pipeline.config import CONF_DIR, Config

GROUPS = ["explore", "perception", "recon", "memory", "baseline", "localize", "eval"]


def _leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    return a == b


@pytest.mark.parametrize("group", GROUPS)
def test_dataclass_defaults_equal_default_yaml(group):
    yaml = OmegaConf.to_container(OmegaConf.load(CONF_DIR / group / "default.yaml"))
    yaml.pop("defaults", None)
    dc = OmegaConf.to_container(OmegaConf.structured(Config)[group])
    diffs = []
    for key, v in _leaves(yaml):
        node = dc
        for part in key.split("."):
            assert isinstance(node, dict) and part in node, f"{group}.{key} is in the YAML but not in the schema"
            node = node[part]
        if not _same(node, v):
            diffs.append(f"{group}.{key}: yaml {v!r} vs dataclass {node!r}")
    assert not diffs, "dataclass defaults differ from conf/*/default.yaml:\n" + "\n".join(diffs)


def test_the_checker_sees_a_difference():
    """The comparison itself is not vacuous: a changed value is reported as different."""
    assert not _same("sim", "classical") and not _same(30, 4) and _same(4, 4.0) and not _same(True, 1)


def test_perception_defaults_are_the_offline_backends():
    from pipeline.perception.config import PerceptionConfig

    assert (PerceptionConfig().segmenter, PerceptionConfig().encoder) == ("classical", "tinyvlm")
