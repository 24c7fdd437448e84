"""``make check-repro``: does this machine compute the same bytes as the reference run?

    python -m pipeline.eval.repro scene=tiny              # compare with benchmarks/results/repro_tiny.json
    python -m pipeline.eval.repro scene=demo write=true   # (re)write the reference of the demo house
    python -m pipeline.eval.repro scene=tiny ref=PATH out=PATH [hydra overrides ...]

It runs ``score`` for the scene (every stage, reusing cached artifacts) and fingerprints each stage: its
key, and a content hash of every output file (zarr chunks and metadata as written; parquet tables
through their decoded contents without the wall-clock timing columns; manifests excluded: they hold
times and hosts). Then it prints, per stage, whether key and content match the reference and which
files differ. Keys contain the numerics fingerprint (pipeline/numerics.py: pinned instruction-set
levels, library versions, the CPU's ISA class), so another machine of the same ISA class with the pins
in effect should match keys *and* contents; a reference made on another ISA class (another CPU vendor
or x86-64 level) has other keys by construction, and the check says so ("keys differ: other ISA
class"). A key that differs with contents that match means other library versions or pins that
happen to give the same bytes; contents that differ under the same key are what must never happen
(a shared cache would mix them). References record the CPU that made them (model, vendor, ISA
class). Exit status: 0 all contents match, 1 some differ, 2 bad input.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pipeline.errors import UserError

REPO = Path(__file__).resolve().parents[2]
RESULTS = REPO / "benchmarks" / "results"
#: parquet columns holding wall-clock timings (the only content allowed to differ between two runs)
TIMING_COLUMNS = frozenset({"seconds", "encode_ms", "lookup_ms", "wall_s", "time_s"})


def file_digest(path: Path) -> str:
    """xxh3-64 of a file's content; parquet tables hashed through their decoded columns without timings."""
    import xxhash

    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        t = pq.read_table(path)
        t = t.drop([c for c in t.column_names if c in TIMING_COLUMNS])
        return xxhash.xxh3_64_hexdigest(repr(t.schema).encode() + b"\n" + repr(t.to_pydict()).encode())
    h = xxhash.xxh3_64()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def artifact_hashes(path: Path) -> dict[str, str]:
    """Per output file of an artifact (relative path -> digest), manifest excluded."""
    return {f.relative_to(path).as_posix(): file_digest(f) for f in sorted(Path(path).rglob("*"))
            if f.is_file() and f.name != "manifest.json"}


def stage_record(art) -> dict:
    import xxhash

    files = artifact_hashes(art.path)
    content = xxhash.xxh3_64_hexdigest(json.dumps(files, sort_keys=True).encode())
    rec = {"key": art.key, "content": content, "files": files}
    summary = art.manifest.get("summary") or {}
    if summary:
        rec["summary"] = summary
    return rec


def isa_note(ref: dict, now: dict) -> str | None:
    """``other ISA class (reference: A, here: B)`` when both runs record their ISA class and the classes
    differ (their keys then differ by construction), else None."""
    a, b = ((r.get("numerics") or {}).get("isa_class") for r in (ref, now))
    return f"other ISA class (reference: {a}, here: {b})" if a and b and a != b else None


def compare(ref: dict, now: dict) -> tuple[list[str], bool]:
    """Lines saying per stage whether key and content match; True when every content matches."""
    lines, ok = [], True
    other_isa = isa_note(ref, now) is not None
    for stage in ref["stages"]:
        r, n = ref["stages"][stage], now["stages"].get(stage)
        if n is None:
            lines.append(f"{stage:<12} missing in this run")
            ok = False
            continue
        key = "key same" if r["key"] == n["key"] else \
            "key differs: other ISA class" if other_isa else "key differs"
        if r["content"] == n["content"]:
            lines.append(f"{stage:<12} MATCH    ({key})")
            continue
        ok = False
        diff = sorted(f for f in set(r["files"]) | set(n["files"]) if r["files"].get(f) != n["files"].get(f))
        shown = ", ".join(diff[:6]) + (f" and {len(diff) - 6} more" if len(diff) > 6 else "")
        lines.append(f"{stage:<12} DIFFERS  ({key}; {len(diff)} of {len(r['files'])} files: {shown})")
    return lines, ok


def run(overrides: list[str]) -> dict:
    """Run ``score`` with ``overrides`` and fingerprint every stage."""
    from pipeline import runner
    from pipeline.eval.results import machine
    from pipeline.numerics import cpu_summary, fingerprint

    cfg = runner.compose(overrides)
    runner.configure_threads(cfg)
    arts = runner.run_target(cfg, "score")
    return {"scene": str(cfg.scene.name), "overrides": [o for o in overrides if not o.startswith("runtime.")],
            "machine": machine(), "cpu": cpu_summary(), "numerics": fingerprint(),
            "torch_threads": arts["score"].manifest.get("torch_threads"),
            "stages": {n: stage_record(a) for n, a in arts.items()}}


USAGE = """usage: python -m pipeline.eval.repro [scene=tiny] [options] [hydra overrides ...]   (make check-repro SCENE=...)

Runs score for the scene (cached stages reused) and compares every stage's key and content hash with the
reference benchmarks/results/repro_<scene>.json. Exit 0: all contents match, 1: some differ, 2: bad input.

options:
  write=true       (re)write the reference instead of comparing (updates the tracked file)
  ref=PATH         compare with another reference
  out=PATH         also write this run's fingerprints as JSON
"""


def main(argv: list[str]) -> int:
    from pipeline.studies import answer_help

    if answer_help(argv, USAGE):
        return 0
    opts = {a.split("=", 1)[0]: a.split("=", 1)[1] for a in argv if a.split("=", 1)[0] in ("write", "ref", "out")}
    over = [a for a in argv if a.split("=", 1)[0] not in opts]
    try:
        scene = next((a.split("=", 1)[1] for a in over if a.startswith("scene=")), None)
        if scene is None:
            over = ["scene=demo"] + over
            scene = "demo"
        ref_path = Path(opts.get("ref", RESULTS / f"repro_{scene}.json"))
        write = opts.get("write", "false").lower() == "true"
        ref = None
        if not write:
            if not ref_path.exists():
                raise UserError(f"no reference {ref_path}; write one with `make check-repro SCENE={scene} ARGS=write=true`")
            ref = json.loads(ref_path.read_text())
            given = [o for o in over if not o.startswith(("runtime.", "scene="))]
            if given and sorted(given) != sorted(o for o in ref["overrides"] if not o.startswith("scene=")):
                raise UserError(f"{ref_path} was made with overrides {ref['overrides']}, this run has {over}; "
                                "give the same ones, none, or write=true for a new reference")
            over = list(ref["overrides"]) + [o for o in over if o.startswith("runtime.")]
        now = run(over)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if "out" in opts:
        Path(opts["out"]).write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
    if write:
        ref_path.parent.mkdir(parents=True, exist_ok=True)
        ref_path.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"wrote {ref_path} ({len(now['stages'])} stages)")
        return 0
    lines, ok = compare(ref, now)
    print(f"\nReproducibility of scene {scene} against {ref_path}")
    print(f"  reference: {ref['machine']}\n  this run:  {now['machine']}")
    print(f"  reference CPU: {_cpu_line(ref)}\n  this CPU:      {_cpu_line(now)}")
    note = isa_note(ref, now)
    if note:
        print(f"  keys differ: {note}: a cache never serves one class's artifacts to the other")
    elif "isa_class" not in ref["numerics"]:
        print("  the reference records no ISA class (written before the class entered the keys): every key "
              f"differs; rewrite it with `make check-repro SCENE={scene} ARGS=write=true`")
    for k in ("torch_cpu_capability", "numba_cpu", "numpy_dispatch", "torch", "numba", "numpy", "open3d", "libc"):
        a, b = ref["numerics"].get(k), now["numerics"].get(k)
        if a != b:
            print(f"  numerics differ: {k} reference {a} / here {b}")
    print("\n".join("  " + ln for ln in lines))
    same_key = [s for s in ref["stages"] if s in now["stages"] and ref["stages"][s]["key"] == now["stages"][s]["key"]
                and ref["stages"][s]["content"] != now["stages"][s]["content"]]
    if ok:
        print("all stages match")
    elif same_key:
        print(f"{', '.join(same_key)} differ under the same key: something the key does not capture, a "
              "CPU-dependent path or a code change without a stage version bump (bisect two machines with "
              "`make numerics-probe`; docs/architecture.md \"One result on every machine\")")
    else:
        print("some stages differ, and so do their keys (a shared cache keeps them apart; docs/architecture.md "
              "\"One result on every machine\")")
    return 0 if ok else 1


def _cpu_line(rec: dict) -> str:
    """``model (ISA class)`` of a run record; references written before CPUs were recorded say so."""
    cpu = rec.get("cpu")
    if not cpu:
        return f"not recorded (ISA class {rec['numerics'].get('isa_class', 'not recorded')})"
    return f"{cpu['model']} ({cpu['isa_class']})"


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
