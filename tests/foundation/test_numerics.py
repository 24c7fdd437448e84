"""CPU-independent numerics: the pins, the fingerprint in every key, no fast-math kernels."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline import numerics
from pipeline.runner import compute_key, compute_keys, run_target
from tests.foundation.toy_pipeline import REGISTRY, make_cfg

REPO = Path(__file__).resolve().parents[2]


def test_fingerprint_changes_the_key(tmp_path):
    spec, cfg = REGISTRY["a"].spec, make_cfg(str(tmp_path))
    fp = numerics.fingerprint()
    assert compute_key(spec, cfg, {}) == compute_key(spec, cfg, {}, numerics=fp)   # default: this process's
    for field, value in (("torch_cpu_capability", "AVX512"), ("numba_cpu", "skylake-avx512"), ("torch", "9.9"),
                         ("numpy_dispatch", ["X86_V3", "X86_V4"]), ("machine", "aarch64")):
        other = {**fp, field: value}
        assert compute_key(spec, cfg, {}, numerics=other) != compute_key(spec, cfg, {}, numerics=fp), field


def test_fingerprint_does_not_depend_on_what_was_imported():
    """Keys are computed before and after stages import more libraries (SciPy brings its own OpenBLAS)."""
    numerics._fingerprint.cache_clear()
    before = numerics.fingerprint()
    import scipy.linalg  # noqa: F401
    import scipy.ndimage  # noqa: F401

    numerics._fingerprint.cache_clear()
    assert numerics.fingerprint() == before
    assert len(before.get("blas", ["numpy's"])) == 1          # NumPy's OpenBLAS, found


def test_other_numerics_recompute_instead_of_reusing(tmp_path, monkeypatch):
    cfg = make_cfg(str(tmp_path))
    msgs: list[str] = []
    first = run_target(cfg, registry=REGISTRY, report=msgs.append)
    fp = numerics.fingerprint()
    monkeypatch.setattr(numerics, "fingerprint", lambda: {**fp, "torch_cpu_capability": "AVX512"})
    msgs.clear()
    second = run_target(cfg, registry=REGISTRY, report=msgs.append)
    assert len([m for m in msgs if "computing" in m]) == 3
    assert all(first[n].key != second[n].key for n in "abc")
    assert second["a"].manifest["numerics"]["torch_cpu_capability"] == "AVX512"
    assert first["a"].manifest["numerics"] == fp


def test_pins_are_defaults_and_native_pins_nothing(monkeypatch):
    if not numerics._is_x86():
        pytest.skip("pins are x86-64 only")
    for k in numerics.NUMERICS_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("ATEN_CPU_CAPABILITY", "default")        # the user's own choice is kept
    monkeypatch.delenv(numerics.MODE_VAR, raising=False)
    monkeypatch.setattr(numerics, "_cpu_flags", lambda: {"sse2", "avx", "avx2", "fma"})
    applied = numerics.pin_environment()
    assert applied["NUMBA_CPU_NAME"] == "x86-64-v3" and os.environ["NUMBA_CPU_NAME"] == "x86-64-v3"
    assert os.environ["ATEN_CPU_CAPABILITY"] == "default" and os.environ["NUMBA_CPU_FEATURES"] == ""
    for k in numerics.NUMERICS_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv(numerics.MODE_VAR, "native")
    assert numerics.pin_environment() == {} and not any(k in os.environ for k in numerics.NUMERICS_VARS)


def test_late_pins_names_numpy_imported_before_pipeline(monkeypatch):
    """A process that imported NumPy before ``pipeline`` (a pytest plugin did, on an AVX-512 machine) keeps
    NumPy's native dispatch and BLAS kernels; late_pins says so. Hand-made fingerprints, any CPU."""
    monkeypatch.delenv(numerics.MODE_VAR, raising=False)
    monkeypatch.setattr(numerics, "_is_x86", lambda: True)
    monkeypatch.setattr(numerics, "_cpu_flags", lambda: {"avx2", "fma"})
    for k, v in numerics.X86_PINS.items():
        monkeypatch.setenv(k, v)
    ok = {"torch_cpu_capability": "AVX2", "numba_cpu": "x86-64-v3", "numpy_dispatch": ["X86_V3"],
          "blas": ["openblas 0.3.31 Haswell"]}
    monkeypatch.setattr(numerics, "fingerprint", lambda: ok)
    assert numerics.late_pins() == []
    late = {**ok, "numpy_dispatch": ["AVX512_ICL", "X86_V3", "X86_V4"], "blas": ["openblas 0.3.31 SkylakeX"]}
    monkeypatch.setattr(numerics, "fingerprint", lambda: late)
    bad = numerics.late_pins()
    assert len(bad) == 2 and "AVX512_ICL X86_V4" in bad[0] and "SkylakeX" in bad[1]


def test_the_test_process_honours_every_pin():
    """pytest loads ``pipeline`` with ``-p pipeline`` (pyproject addopts), before the plugins that import
    NumPy (zarr's): the process the tests run in has the pins in effect."""
    assert numerics.late_pins() == []


def test_no_pins_on_a_cpu_without_avx2(monkeypatch):
    """The pinned x86-64-v3 kernels would not run on an older x86 CPU: it gets no pins (its own numerics,
    kept apart by the fingerprint); unreadable flags keep the pins."""
    if not numerics._is_x86():
        pytest.skip("pins are x86-64 only")
    monkeypatch.delenv(numerics.MODE_VAR, raising=False)
    monkeypatch.setattr(numerics, "_cpu_flags", lambda: {"sse2", "sse4_2", "avx"})
    assert numerics.pins() == {}
    monkeypatch.setattr(numerics, "_cpu_flags", lambda: {"sse2", "avx", "avx2", "fma"})
    assert numerics.pins() == numerics.X86_PINS
    monkeypatch.setattr(numerics, "_cpu_flags", lambda: None)
    assert numerics.pins() == numerics.X86_PINS


_PROBE = """
import json, pipeline
from pipeline.numerics import fingerprint
from pipeline.runner import compute_keys
from tests.foundation.toy_pipeline import REGISTRY, make_cfg
print(json.dumps({"fp": fingerprint(), "keys": compute_keys(REGISTRY, make_cfg("unused"), "c")}))
"""


def _probe(env_over: dict) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in numerics.NUMERICS_VARS and k != numerics.MODE_VAR}
    env.update(env_over, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, cwd=REPO, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_fresh_process_runs_the_pinned_levels_and_native_gets_other_keys():
    if not numerics._is_x86():
        pytest.skip("pins are x86-64 only")
    pinned = _probe({})
    fp = pinned["fp"]
    assert fp["torch_cpu_capability"] in ("AVX2", "DEFAULT")        # never above the pin
    assert fp["numba_cpu"] == "x86-64-v3" and fp["numba_features"] == ""
    assert "X86_V4" not in fp["numpy_dispatch"]
    assert pinned["keys"] == compute_keys(REGISTRY, make_cfg("unused"), "c")   # this (pinned) process agrees
    native = _probe({numerics.MODE_VAR: "native"})
    assert native["fp"]["env"] == {} and native["fp"]["numba_cpu"] != "x86-64-v3"
    assert all(native["keys"][n] != pinned["keys"][n] for n in "abc")


def _numba_kernels_with_fastmath() -> list[str]:
    bad = []
    for f in sorted((REPO / "pipeline").rglob("*.py")):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Call):
                for kw in node.keywords:
                    if kw.arg == "fastmath" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False):
                        bad.append(f"{f.relative_to(REPO)}:{node.lineno}")
    return bad


def test_no_fast_math_in_numba_kernels():
    """fastmath lets LLVM reassociate sums and contract to FMA by target: results would follow the CPU."""
    assert _numba_kernels_with_fastmath() == []
    from numba.core.registry import CPUDispatcher

    from pipeline.memory import sparse
    from pipeline.splat import numba_backend as nb

    for mod in (nb, sparse):
        kernels = [v for v in vars(mod).values() if isinstance(v, CPUDispatcher)]
        assert kernels and all(not k.targetoptions.get("fastmath") for k in kernels), mod.__name__


# ----------------------------------------------------------------------------- ISA class

_INTEL_AVX512 = """processor	: 0
vendor_id	: GenuineIntel
cpu family	: 6
model		: 106
model name	: Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz
flags		: fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse sse2 ss ht syscall nx pdpe1gb rdtscp lm constant_tsc rep_good nopl xtopology nonstop_tsc cpuid tsc_known_freq pni pclmulqdq ssse3 fma cx16 pcid sse4_1 sse4_2 x2apic movbe popcnt tsc_deadline_timer aes xsave avx f16c rdrand hypervisor lahf_lm abm 3dnowprefetch invpcid_single ssbd ibrs ibpb stibp ibrs_enhanced fsgsbase tsc_adjust bmi1 avx2 smep bmi2 erms invpcid avx512f avx512dq rdseed adx smap avx512ifma clflushopt clwb avx512cd sha_ni avx512bw avx512vl xsaveopt xsavec xgetbv1 xsaves wbnoinvd ida arat avx512vbmi pku ospke avx512_vbmi2 gfni vaes vpclmulqdq avx512_vnni avx512_bitalg tme avx512_vpopcntdq rdpid md_clear flush_l1d arch_capabilities

processor	: 1
vendor_id	: GenuineIntel
model name	: Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz
flags		: fpu sse sse2
"""

_AMD_ZEN2 = """processor	: 0
vendor_id	: AuthenticAMD
cpu family	: 23
model		: 49
model name	: AMD EPYC 7742 64-Core Processor
flags		: fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr sse sse2 ht syscall nx mmxext fxsr_opt pdpe1gb rdtscp lm constant_tsc rep_good nopl nonstop_tsc cpuid extd_apicid aperfmperf pni pclmulqdq monitor ssse3 fma cx16 sse4_1 sse4_2 movbe popcnt aes xsave avx f16c rdrand lahf_lm cmp_legacy svm extapic cr8_legacy abm sse4a misalignsse 3dnowprefetch osvw ibs skinit wdt tce topoext perfctr_core perfctr_nb bpext perfctr_llc mwaitx cpb cat_l3 cdp_l3 hw_pstate ssbd mba ibrs ibpb stibp vmmcall fsgsbase bmi1 avx2 smep bmi2 cqm rdt_a rdseed adx smap clflushopt clwb sha_ni xsaveopt xsavec xgetbv1 xsaves cqm_llc cqm_occup_llc cqm_mbm_total cqm_mbm_local clzero irperf xsaveerptr rdpru wbnoinvd arat npt lbrv svm_lock nrip_save tsc_scale vmcb_clean flushbyasid decodeassists pausefilter pfthreshold avic v_vmsave_vmload vgif umip rdpid overflow_recov succor smca
"""

# Sandy Bridge: AVX but no AVX2 / FMA / BMI
_INTEL_NO_AVX2 = """processor	: 0
vendor_id	: GenuineIntel
model name	: Intel(R) Xeon(R) CPU E5-2670 0 @ 2.60GHz
flags		: fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush dts acpi mmx fxsr sse sse2 ss ht tm pbe syscall nx pdpe1gb rdtscp lm constant_tsc arch_perfmon pebs bts rep_good nopl xtopology nonstop_tsc aperfmperf pni pclmulqdq dtes64 monitor ds_cpl vmx smx est tm2 ssse3 cx16 xtpr pdcm pcid dca sse4_1 sse4_2 x2apic popcnt tsc_deadline_timer aes xsave avx lahf_lm epb pti ssbd ibrs ibpb stibp tpr_shadow vnmi flexpriority ept vpid xsaveopt dtherm ida arat pln pts md_clear flush_l1d
"""

_GRAVITON3 = """processor	: 0
BogoMIPS	: 2100.00
Features	: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm jscvt fcma lrcpc dcpop sha3 sm3 sm4 asimddp sha512 sve asimdfhm dit uscat ilrcpc flagm ssbs paca pacg dcpodp svei8mm svebf16 i8mm bf16 dgh rng
CPU implementer	: 0x41
CPU architecture: 8
CPU variant	: 0x1
CPU part	: 0xd40
CPU revision	: 1
"""


@pytest.mark.parametrize("text, machine, isa, vendor, model", [
    (_INTEL_AVX512, "x86_64", "GenuineIntel/x86-64-v4", "GenuineIntel", "Intel(R) Xeon(R) Platinum 8375C CPU @ 2.90GHz"),
    (_AMD_ZEN2, "x86_64", "AuthenticAMD/x86-64-v3", "AuthenticAMD", "AMD EPYC 7742 64-Core Processor"),
    (_INTEL_NO_AVX2, "x86_64", "GenuineIntel/x86-64-v2", "GenuineIntel", "Intel(R) Xeon(R) CPU E5-2670 0 @ 2.60GHz"),
    (_GRAVITON3, "aarch64", "ARM/aarch64+sve", "ARM", "part 0xd40"),
    (None, "x86_64", "unknown/x86-64-unknown", "unknown", "unknown"),
    (None, "riscv64", "unknown/riscv64", "unknown", "unknown"),
])
def test_isa_class_from_cpuinfo(text, machine, isa, vendor, model):
    c = numerics.parse_cpuinfo(text, machine)
    assert (c["isa_class"], c["vendor"], c["model"]) == (isa, vendor, model)


def test_isa_level_needs_every_flag_of_the_level_and_below():
    """The first processor's flags decide (not the second block's); one missing AVX-512 flag, or a v3 flag
    such as BMI2 missing, drops a level; AVX-512 without the v3 set is not v4."""
    v4 = set(numerics.parse_cpuinfo(_INTEL_AVX512, "x86_64")["flags"])
    assert numerics.x86_level(v4) == "x86-64-v4"
    assert numerics.x86_level(v4 - {"avx512bw"}) == "x86-64-v3"        # e.g. Knights Landing: F/CD, no BW/DQ/VL
    assert numerics.x86_level(v4 - {"bmi2"}) == "x86-64-v2"
    assert numerics.x86_level(v4 - {"sse4_2"}) == "x86-64"
    assert numerics.x86_level(set()) == "x86-64"


def test_isa_class_enters_the_key(tmp_path):
    """Two fingerprints that differ only in the ISA class give other keys: a shared cache never serves an
    artifact computed on another CPU vendor or level."""
    spec, cfg = REGISTRY["a"].spec, make_cfg(str(tmp_path))
    fp = numerics.fingerprint()
    assert fp["isa_class"] == numerics.isa_class()
    intel = {**fp, "isa_class": "GenuineIntel/x86-64-v4"}
    amd = {**fp, "isa_class": "AuthenticAMD/x86-64-v3"}
    assert compute_key(spec, cfg, {}, numerics=intel) != compute_key(spec, cfg, {}, numerics=amd)
    assert compute_key(spec, cfg, {}, numerics=dict(amd)) == compute_key(spec, cfg, {}, numerics=amd)


def test_numba_svml_is_pinned_off():
    """numba would use Intel's SVML (other roundings than glibc's libm) wherever an icc_rt package is
    installed; the pin turns it off and the fingerprint records what numba does."""
    if not numerics._is_x86():
        pytest.skip("pins are x86-64 only")
    assert numerics.X86_PINS["NUMBA_DISABLE_INTEL_SVML"] == "1"
    assert numerics.fingerprint()["numba_svml"] is False
