"""Hydra callback: at the end of a multirun, one table of each job's overrides and scores."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from pipeline.config import resolve_path


def collect(sweep_dir: Path) -> pd.DataFrame:
    rows = []
    for f in sorted(Path(sweep_dir).glob("*/result.json")):
        r = json.loads(f.read_text())
        row = {"job": f.parent.name, "overrides": " ".join(r["overrides"]), "seconds": r["seconds"]}
        row.update(r.get("scores", {}))
        rows.append(row)
    return pd.DataFrame(rows)


class SweepSummary(Callback):
    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = resolve_path(config.hydra.sweep.dir)
        df = collect(sweep_dir)
        if df.empty:
            print(f"sweep {sweep_dir}: no job wrote a result")
            return
        df.to_parquet(sweep_dir / "sweep_summary.parquet", index=False)
        md = df.to_markdown(index=False) if _has_tabulate() else df.to_string(index=False)
        (sweep_dir / "sweep_summary.md").write_text(md + "\n")
        print(f"\nSweep summary ({sweep_dir / 'sweep_summary.parquet'}):\n{df.to_string(index=False)}")


def _has_tabulate() -> bool:
    try:
        import tabulate  # noqa: F401

        return True
    except ImportError:
        return False
