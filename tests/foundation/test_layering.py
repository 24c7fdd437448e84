"""The library does not depend on the benchmark scripts: nothing under pipeline/ or stages/
imports ``benchmarks``."""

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
