"""The navigation benchmark's per-step run drives the navigate stage's own verifier (the gated frame rule
at candidates), so `make bench ARGS=only=nav` cannot drift from the defaults it times."""

from benchmarks.bench_nav import per_step


def test_per_step_bench_runs_with_the_default_verifier():
    r = per_step(quick=True)
    assert r["steps"] > 0 and r["components"]["render"]["n"] >= r["steps"]
    assert r["components"]["verify_call"]["n"] > 0          # the scans at the candidates were verified
