"""The numerics probe (pipeline/numerics_probe.py): digests, selection, and the comparison of two probe files."""

from __future__ import annotations

import json

import numpy as np

from pipeline import numerics_probe as probe


def _record(isa: str, kernels: dict, threads: int = 1) -> dict:
    return {"probe_version": probe.PROBE_VERSION, "threads": threads,
            "cpu": {"model": f"cpu of {isa}", "vendor": isa.split("/")[0], "isa_class": isa, "flags": []},
            "numerics": {"isa_class": isa, "numpy": "2.4.6"}, "kernels": kernels}


def test_compare_names_matching_differing_and_missing_kernels(tmp_path, capsys):
    a = _record("GenuineIntel/x86-64-v4", {"render.raycast.t": "aa", "numpy.exp.float32": "11", "torch.matmul": "cc"})
    b = _record("AuthenticAMD/x86-64-v3", {"render.raycast.t": "ab", "numpy.exp.float32": "11", "torch.exp": "dd"})
    lines, ok = probe.compare(a, b)
    assert not ok
    verdict = {ln.split()[0]: " ".join(ln.split()[1:]) for ln in lines if ln.split()[0] in a["kernels"] | b["kernels"]}
    assert verdict == {"render.raycast.t": "DIFFER", "numpy.exp.float32": "MATCH", "torch.matmul": "missing in B",
                       "torch.exp": "missing in A"}
    assert any("numerics differ: isa_class" in ln and "GenuineIntel/x86-64-v4" in ln for ln in lines)
    assert lines[-1].strip() == "1 of 2 kernels differ"

    pa, pb = tmp_path / "a.json", tmp_path / "b.json"
    pa.write_text(json.dumps(a))
    pb.write_text(json.dumps(b))
    assert probe.main(["--compare", str(pa), str(pb)]) == 1
    out = capsys.readouterr().out
    assert "render.raycast.t" in out and "DIFFER" in out
    pb.write_text(json.dumps({**a, "kernels": dict(a["kernels"])}))
    assert probe.main(["--compare", str(pa), str(pb)]) == 0
    assert "0 of 3 kernels differ" in capsys.readouterr().out


def test_compare_warns_about_other_thread_counts():
    k = {"openblas.matmul.float32": "aa"}
    lines, ok = probe.compare(_record("AuthenticAMD/x86-64-v3", k), _record("AuthenticAMD/x86-64-v3", k, threads=2))
    assert ok and any("thread counts differ" in ln for ln in lines)


def test_digest_sees_dtype_shape_and_one_bit():
    x = np.arange(12, dtype=np.float32)
    assert probe.digest(x) == probe.digest(x.copy())
    assert probe.digest(x) != probe.digest(x.reshape(3, 4))
    assert probe.digest(x) != probe.digest(x.astype(np.float64))
    y = x.copy()
    y.view(np.int32)[5] ^= 1                       # one last-bit change
    assert probe.digest(x) != probe.digest(y)


def test_a_selected_run_is_reproducible_in_one_process():
    """Selected groups only (fast): same digests twice, every kernel named after its group, the record
    holds the CPU and the numerics fingerprint."""
    one = probe.run_probe(only=("numpy", "openblas"))
    two = probe.run_probe(only=("numpy.exp", "openblas"))
    assert one["kernels"] and all(k.startswith(("numpy.", "openblas.")) for k in one["kernels"])
    assert set(two["kernels"]) == {"numpy.exp.float32", "numpy.exp.float64", "openblas.matmul.float32",
                                   "openblas.matmul.float64"}
    assert all(one["kernels"][k] == v for k, v in two["kernels"].items())
    assert one["cpu"]["isa_class"] == one["numerics"]["isa_class"]
    assert set(one["seconds"]) == {"numpy", "openblas"}
