"""Rerun the fault and bad-input probe on ``scene=tiny``: nine cases, one line and an exit code each.

Usage (from the repository root)::

    .venv/bin/python scripts/probe_faults.py [--root DIR] [--only 1,4,9] [--keep]

Every case runs the real command line (``python -m pipeline ...``) or the real viewer against a private
artifact root (default: a fresh temp dir, removed at the end unless ``--keep``), prints

    case <n> <name>: <what happened> (exit <code>, want <code>) ok | FAIL

and the script exits 0 when every case is ``ok``, 1 otherwise. The disk faults are a real 64 kB tmpfs
(filled, or remounted read-only) when run as root, else the test suite's write-fault hook
(tests/foundation/faultfs.py). Cases 8 and 9 build the tiny house's artifacts (every ``fast`` profile;
a few minutes on 2 cores, cached in the root for reruns); case 9 needs the system Chromium.

 1 full disk, status          works: exit 0, no traceback
 2 full disk, clean           works (frees a killed run's tmp dir): exit 0
 3 full disk, run             one line, exit 3, no tmp dir left
 4 read-only root, run        one line, exit 3
 5 root is a file             one line, exit 2 for run, status and clean
 6 goal set without episodes  scene.goals.n_episodes=0: one line, exit 2, nothing written
 7 link out of the store      goals.parquet replaced by a symlink to an identical file outside the root:
                              status says damaged, the next run recomputes it (exit 0), no link served
 8 killed navigate run        kill -9 of a nav.workers=2 run: no worker or resource tracker left, status
                              shows no live writer
 9 viewer                     injected query texts (iframe srcdoc script, img onerror) and a lone surrogate
                              are shown literally and run nothing in headless Chromium; the entry panel's
                              crops show pixels
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

FAST = sorted(p.parent.name for p in (REPO / "conf").glob("*/fast.yaml") if p.parent.name not in ("scene", "hydra"))
TINY = ["scene=tiny", *[f"{g}=fast" for g in FAST], "runtime.progress=false"]


def cli(args: list[str], root: Path, env: dict | None = None, timeout: float = 1800) -> subprocess.CompletedProcess:
    e = {**os.environ, "PYTHONPATH": str(REPO), "LAGMEMO_ARTIFACTS": str(root), **(env or {})}
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=REPO, env=e, capture_output=True, text=True,
                          timeout=timeout)


def last_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    if "Traceback" in r.stderr or "Logging error" in r.stderr:
        return f"TRACEBACK ({len(lines)} lines): {lines[-1] if lines else ''}"
    if len(lines) > 1:
        return f"{len(lines)} lines: {lines[-1]}"
    return lines[0] if lines else (r.stdout.strip().splitlines() or [""])[-1]


class Probe:
    def __init__(self, root: Path):
        self.root, self.failed = root, 0

    def report(self, n: int, name: str, what: str, code: int, want: int, ok: bool) -> None:
        ok = ok and code == want
        self.failed += not ok
        print(f"case {n} {name}: {what} (exit {code}, want {want}) {'ok' if ok else 'FAIL'}", flush=True)

    # ------------------------------------------------------------------ disk faults (cases 1-5)
    def disk(self, only: set[int]) -> None:
        from tests.foundation.faultfs import fault_root

        def leftover(root: Path) -> None:
            d = root / "tiny" / "goals" / "0123456789abcdef.tmp-0123456789ab"
            d.mkdir(parents=True)
            (d / "part.bin").write_bytes(b"x" * 1000)

        base = Path(tempfile.mkdtemp(prefix="probe-disk-"))
        try:
            if only & {1, 2, 3}:
                with fault_root(base, "full", setup=leftover) as (root, env):
                    if 1 in only:
                        r = cli(["status", "stage=goals", *TINY], root, env)
                        self.report(1, "full disk, status", last_line(r) if r.stderr else "status table printed",
                                    r.returncode, 0, not r.stderr)
                    if 2 in only:
                        r = cli(["clean", *TINY], root, env)
                        self.report(2, "full disk, clean", last_line(r) if r.stderr else r.stdout.strip().splitlines()[-1],
                                    r.returncode, 0, not r.stderr and not list(root.rglob("*.tmp-*")))
                    if 3 in only:
                        before = set(root.rglob("*.tmp-*"))
                        r = cli(["stage=goals", *TINY], root, env)
                        tmp = set(root.rglob("*.tmp-*")) - before
                        self.report(3, "full disk, run", last_line(r) + (f"; {len(tmp)} tmp dirs left" if tmp else ""),
                                    r.returncode, 3, r.stderr.strip().count("\n") == 0 and not tmp)
            if 4 in only:
                with fault_root(base, "readonly") as (root, env):
                    r = cli(["stage=goals", *TINY], root, env)
                    self.report(4, "read-only root, run", last_line(r), r.returncode, 3, r.stderr.strip().count("\n") == 0)
            if 5 in only:
                f = base / "a-file"
                f.write_text("x")
                codes, lines = [], []
                for args in (["stage=goals"], ["status"], ["clean"]):
                    r = cli([*args, *TINY], f)
                    codes.append(r.returncode)
                    lines.append(r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr)
                self.report(5, "root is a file", f"{last_line(r)} (run, status, clean: exit {codes})",
                            max(codes), 2, all(lines) and set(codes) == {2})
        finally:
            shutil.rmtree(base, ignore_errors=True)

    # ------------------------------------------------------------------ bad input and the store (cases 6-7)
    def no_episodes(self) -> None:
        listing = lambda: sorted(p for p in self.root.rglob("*") if "_hydra" not in p.parts)  # noqa: E731
        before = listing()
        r = cli(["stage=navigate", "scene.goals.n_episodes=0", *TINY], self.root)
        self.report(6, "goal set without episodes", last_line(r), r.returncode, 2,
                    r.stderr.strip().count("\n") == 0 and listing() == before)

    def symlink_out(self) -> None:
        r = cli(["stage=goals", *TINY], self.root)
        if r.returncode != 0:
            return self.report(7, "link out of the store", f"building goals failed: {last_line(r)}", r.returncode, 0, False)
        from pipeline.runner import compose, compute_keys, load_registry

        key = compute_keys(load_registry(), compose([*TINY, f"paths.artifacts={self.root}"]), "goals")["goals"]
        f = self.root / "tiny" / "goals" / key / "goals.parquet"
        outside = Path(tempfile.mkdtemp(prefix="probe-outside-")) / "goals.parquet"
        shutil.copyfile(f, outside)
        f.unlink()
        f.symlink_to(outside)
        st = cli(["status", "stage=goals", *TINY], self.root)
        damaged = any(ln.split()[:3] == ["goals", key, "damaged"] for ln in st.stdout.splitlines())
        r = cli(["stage=goals", *TINY], self.root)
        fixed = f.is_file() and not f.is_symlink()
        self.report(7, "link out of the store", f"status: {'damaged' if damaged else 'NOT damaged'}; run: "
                    f"{'recomputed, no link' if fixed else 'link still there'}", r.returncode, 0, damaged and fixed)
        shutil.rmtree(outside.parent, ignore_errors=True)

    # ------------------------------------------------------------------ killed navigate run (case 8)
    def killed_navigate(self, budget_s: float = 1800) -> None:
        import psutil

        e = {**os.environ, "PYTHONPATH": str(REPO), "LAGMEMO_ARTIFACTS": str(self.root)}
        args = ["stage=navigate", *TINY, "nav.workers=2", "nav.max_subtasks=0"]   # every subtask: still running at the kill
        p = subprocess.Popen([sys.executable, "-m", "pipeline", *args], cwd=REPO, env=e,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        t0, kids = time.monotonic(), []
        while time.monotonic() - t0 < budget_s and p.poll() is None:   # upstream first, then the workers spawn
            try:
                kids = psutil.Process(p.pid).children(recursive=True)
            except psutil.NoSuchProcess:
                break
            if sum("spawn_main" in " ".join(c.cmdline()) for c in kids if c.is_running()) >= 2:
                time.sleep(2)                                         # let them get to work
                kids = psutil.Process(p.pid).children(recursive=True)
                break
            time.sleep(1)
        if p.poll() is not None:
            return self.report(8, "killed navigate run", f"navigate ended before its workers started: "
                               f"{(p.stderr.read() or '').strip().splitlines()[-1:]}", p.returncode, 0, False)
        pids = [c.pid for c in kids]
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
        t1 = time.monotonic()

        from pipeline.workers import live_pids

        while live_pids(pids) and time.monotonic() - t1 < 30:
            time.sleep(0.2)
        left, gone_s = live_pids(pids), time.monotonic() - t1
        for pid in left:
            os.kill(pid, signal.SIGKILL)
        st = cli(["status", "stage=navigate", *TINY], self.root)
        writing = "being written" in st.stdout
        self.report(8, "killed navigate run", f"{len(pids)} child processes, {len(left)} alive "
                    f"{gone_s:.1f}s after the kill; status: "
                    f"{'a live writer listed' if writing else 'no live writer'}", 0, 0, not left and not writing)

    # ------------------------------------------------------------------ viewer (case 9)
    def viewer(self) -> None:
        from pipeline.runner import compose
        from pipeline.viewer.app import open_viewer
        from pipeline.viewer.browser import browser_page

        r = cli(["stage=localize", *TINY], self.root)
        if r.returncode != 0:
            return self.report(9, "viewer", f"building the artifacts failed: {last_line(r)}", r.returncode, 0, False)
        ov = [*TINY, f"paths.artifacts={self.root}", "view.port=0"]
        v = open_viewer(compose(ov), ov)
        v.start()
        problems = []
        try:
            with browser_page() as page:
                page.goto(v.url, wait_until="domcontentloaded", timeout=120_000)
                page.get_by_text("LagMemo viewer: tiny").first.wait_for(timeout=120_000)
                for q in ("""sofa <iframe srcdoc="<script>parent.document.title='XSS-FIRED'</script>"></iframe>""",
                          """chair <img src=x onerror="document.title='XSS-IMG'">""", "sofa \ud800"):
                    v._safe(lambda: v.run_query(text=q))
                    shown = q.encode("utf-8", "backslashreplace").decode()
                    t0 = time.monotonic()
                    while shown not in page.evaluate("document.body.innerText") and time.monotonic() - t0 < 30:
                        time.sleep(0.3)
                    page.wait_for_timeout(3000)
                    if shown not in page.evaluate("document.body.innerText"):
                        problems.append(f"{q[:12]!r} not shown literally")
                    if "XSS" in page.title():
                        problems.append(f"script ran ({page.title()})")
                black = [i for i, c in enumerate(v.state.crops) if c.max() == 0]
                if not v.state.crops or black:
                    problems.append(f"entry crops: {len(v.state.crops)} shown, black: {black}")
        finally:
            v.stop()
        self.report(9, "viewer", "; ".join(problems) or "injections shown literally, no script ran, crops have pixels",
                    0, 0, not problems)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=None, help="artifact root of the probe (default: a fresh temp dir)")
    ap.add_argument("--only", default="1,2,3,4,5,6,7,8,9", help="comma-separated case numbers")
    ap.add_argument("--keep", action="store_true", help="keep the temp root (reruns of cases 8-9 reuse it)")
    a = ap.parse_args()
    only = {int(x) for x in a.only.split(",") if x.strip()}
    root = a.root or Path(tempfile.mkdtemp(prefix="lagmemo-probe-"))
    probe = Probe(root.resolve())
    try:
        probe.disk(only)
        if 6 in only:
            probe.no_episodes()
        if 7 in only:
            probe.symlink_out()
        if 8 in only:
            probe.killed_navigate()
        if 9 in only:
            probe.viewer()
    finally:
        if a.root is None and not a.keep:
            shutil.rmtree(root, ignore_errors=True)
        elif a.root is None:
            print(f"artifacts kept in {root}")
    return 1 if probe.failed else 0


if __name__ == "__main__":
    sys.exit(main())
