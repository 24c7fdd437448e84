"""docs/config.md is generated from the config schema (pipeline/config_doc.py) and cannot go stale: the file equals
the generator's output, names every key of the schema, and the generator reads the fields' comments."""

import importlib.util
import re
import sys
from pathlib import Path

from pipeline import config_doc

REPO = Path(__file__).resolve().parents[2]


def test_config_md_is_up_to_date():
    assert config_doc.DOC.read_text() == config_doc.markdown(), \
        "docs/config.md is stale: run python -m pipeline.config_doc --write"


def test_every_schema_key_is_documented_with_type_and_default():
    from omegaconf import DictConfig, OmegaConf

    from pipeline.config import Config

    leaves = []

    def walk(node, prefix):
        for k in node.keys():
            child = node._get_node(k)
            if isinstance(child, DictConfig) and OmegaConf.get_type(child) is not dict:
                walk(child, f"{prefix}{k}.")
            else:
                leaves.append(f"{prefix}{k}")

    walk(OmegaConf.structured(Config), "")
    assert len(leaves) > 300
    rows = {r.key: r for r in config_doc.rows()}
    text = config_doc.DOC.read_text()
    missing = [k for k in leaves if f"| `{k}` |" not in text]
    assert not missing, f"keys missing from docs/config.md: {missing[:10]}"
    assert all(rows[k].type and rows[k].default for k in leaves)
    assert rows["memory.codebook.sizing"].default == "auto"
    assert rows["paths.artifacts"].default.startswith("${oc.env:LAGMEMO_ARTIFACTS")
    assert rows["runtime.verify"].type == "str" and "xxh3" in rows["runtime.verify"].doc


def test_field_comments_are_read(tmp_path, monkeypatch):
    src = tmp_path / "cfgmod.py"
    src.write_text('''from dataclasses import dataclass, field


@dataclass
class Inner:
    """Inner settings. More."""

    a: int = 1                 # the a value
    #: the b value,
    #: over two lines
    b: float = 2.0
    c: str = "x"               # c starts here
                               # and goes on
    # --- a section
    d: bool = True
''')
    spec = importlib.util.spec_from_file_location("cfgmod", src)
    mod = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "cfgmod", mod)          # inspect.getsource finds a class through its module
    spec.loader.exec_module(mod)
    notes = config_doc._field_comments(mod.Inner)
    assert notes == {"a": "the a value", "b": "the b value, over two lines", "c": "c starts here and goes on"}
    assert config_doc._class_line(mod.Inner) == "Inner settings"


def test_yaml_comments_are_read(tmp_path):
    y = tmp_path / "g.yaml"
    y.write_text("top: 1   # the top\nblock:\n  inner: [a, b]   # the inner\n                   # continued\n"
                 "  quoted: \"x # not a comment\"\n")
    assert config_doc._yaml_comments(y) == {"top": "the top", "block.inner": "the inner continued"}


def test_troubleshooting_covers_the_known_problems():
    text = (REPO / "docs" / "troubleshooting.md").read_text().lower()
    for topic in ("weights", "numba", "chromium", "flock", "damaged"):
        assert topic in text, topic
    assert "troubleshooting.md" in config_doc.DOC.read_text()
    assert re.search(r"make warmup|pipeline\.splat\.warmup", text)
