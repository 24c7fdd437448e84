"""Layering: nothing under pipeline/ or stages/ imports ``benchmarks``; the VLMaps schema does not import its
query (no import circle); the memory stage's kernels live in pipeline.memory."""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_library_never_imports_benchmarks():
    files = sorted((REPO / "pipeline").rglob("*.py")) + sorted((REPO / "stages").rglob("*.py"))
    assert len(files) > 20
    bad = [str(f.relative_to(REPO)) for f in files if "benchmarks" in _imports(f)]
    assert not bad, f"library modules import from benchmarks/: {bad}"


def test_the_checker_finds_such_an_import(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("def g():\n    from benchmarks.run import machine\n")
    assert "benchmarks" in _imports(f)


def _pipeline_imports(path: Path) -> set[str]:
    """Every ``pipeline.*`` module ``path`` imports, at module level or inside functions."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("pipeline")}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0 and node.module.startswith("pipeline"):
            out.add(node.module)
    return out


def test_config_schemas_do_not_import_their_implementations():
    """The VLMaps schema and its query: the query imports the schema (QUERY_MODES lives there), never the reverse."""
    schema = _pipeline_imports(REPO / "pipeline" / "baselines" / "config.py")
    assert not [m for m in schema if m.startswith("pipeline.baselines.vlmaps")], schema
    assert "pipeline.baselines.config" in _pipeline_imports(REPO / "pipeline" / "baselines" / "vlmaps" / "query.py")


def test_memory_kernels_live_in_the_memory_package():
    """The memory stage's sparse kernels are pipeline.memory.sparse; the rasteriser module keeps only its own."""
    import pipeline.splat.numba_backend as nb
    from pipeline.memory import sparse

    for name in ("splat_rows", "label_pairs", "compact_rows"):
        assert hasattr(sparse, name) and not hasattr(nb, name)
    assert "pipeline.splat.numba_backend" not in _pipeline_imports(REPO / "pipeline" / "memory" / "render.py")
