"""Arrow tables and arrays of the ``explore`` and ``goals`` artifacts (schemas in docs/architecture.md).

These are plain functions of numpy / pandas inputs; the stage modules only hand their results
to the artifact writer.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa

from pipeline.camera import c2w_to_habitat


def fixed_list(values: np.ndarray, size: int, dtype: pa.DataType) -> pa.FixedSizeListArray:
    """[N, size] numbers -> Arrow fixed_size_list<dtype, size>."""
    arr = np.asarray(values).reshape(-1, size)
    flat = pa.array(arr.reshape(-1).astype(dtype.to_pandas_dtype()), type=dtype)
    return pa.FixedSizeListArray.from_arrays(flat, size)


def trajectory_table(c2w: np.ndarray, actions: list[str], dt_s: float = 1.0) -> pa.Table:
    """``trajectory.parquet``: frame, t, c2w (row-major OpenCV RDF camera-to-world), Habitat RUB quaternion + position, action."""
    c2w = np.asarray(c2w, np.float64)
    n = len(c2w)
    if len(actions) != n:
        raise ValueError(f"{n} poses but {len(actions)} actions")
    q, p = c2w_to_habitat(c2w)
    cols = {
        "frame": pa.array(np.arange(n, dtype=np.int32)),
        "t": pa.array(np.arange(n, dtype=np.float64) * dt_s),
        "c2w": fixed_list(c2w.reshape(n, 16), 16, pa.float64()),
    }
    for i, k in enumerate(("qx", "qy", "qz", "qw")):
        cols[k] = pa.array(q[:, i])
    for i, k in enumerate(("px", "py", "pz")):
        cols[k] = pa.array(p[:, i])
    cols["action"] = pa.array([str(a) for a in actions], type=pa.string())
    return pa.table(cols)


def c2w_from_trajectory(df: pd.DataFrame | pa.Table) -> np.ndarray:
    """[F, 4, 4] float64 from a trajectory table's ``c2w`` column."""
    if isinstance(df, pa.Table):
        col = df.column("c2w").combine_chunks()
        return np.asarray(col.flatten().to_numpy(zero_copy_only=False), np.float64).reshape(-1, 4, 4)
    return np.stack([np.asarray(v, np.float64).reshape(4, 4) for v in df["c2w"]]) if len(df) else np.zeros((0, 4, 4))


def instances_table(df: pd.DataFrame) -> pa.Table:
    """``instances.parquet`` from the house's instance DataFrame (vectors as fixed-size lists)."""
    n = len(df)
    cols = {
        "instance_id": pa.array(df["instance_id"].to_numpy(np.int32)),
        "category": pa.array(df["category"].astype(str).tolist()),
        "room": pa.array(df["room"].astype(str).tolist()),
        "attributes": pa.array(df["attributes"].astype(str).tolist()),
        "colour": pa.array(df["colour"].astype(str).tolist()),
        "material": pa.array(df["material"].astype(str).tolist()),
        "size": pa.array(df["size"].astype(str).tolist()),
        "color": fixed_list(np.stack(df["color"].to_numpy()) if n else np.zeros((0, 3)), 3, pa.float32()),
        "split": pa.array(df["split"].astype(str).tolist()),
        "is_structure": pa.array(df["is_structure"].astype(bool).tolist()),
        "place": pa.array(df["place"].astype(str).tolist()),
        "support_id": pa.array(df["support_id"].to_numpy(np.int32)),
    }
    for k in ("box_min", "box_max", "center"):
        cols[k] = fixed_list(np.stack(df[k].to_numpy()) if n else np.zeros((0, 3)), 3, pa.float32())
    return pa.table(cols)


GOAL_COLUMNS = ("goal_id", "episode", "subtask", "modality", "query", "category", "image_index", "positions",
                "instance_ids", "split", "scorable", "note", "paraphrase")


def goals_table(rows: list[dict]) -> pa.Table:
    """``goals.parquet`` from goal dicts with the keys of :data:`GOAL_COLUMNS`."""
    pos_type = pa.list_(pa.list_(pa.float32(), 3))
    return pa.table({
        "goal_id": pa.array([r["goal_id"] for r in rows], pa.string()),
        "episode": pa.array([int(r["episode"]) for r in rows], pa.int32()),
        "subtask": pa.array([int(r["subtask"]) for r in rows], pa.int32()),
        "modality": pa.array([r["modality"] for r in rows], pa.string()),
        "query": pa.array([r["query"] for r in rows], pa.string()),
        "category": pa.array([r["category"] for r in rows], pa.string()),
        "image_index": pa.array([int(r["image_index"]) for r in rows], pa.int32()),
        "positions": pa.array([[[float(v) for v in p] for p in r["positions"]] for r in rows], pos_type),
        "instance_ids": pa.array([[int(i) for i in r["instance_ids"]] for r in rows], pa.list_(pa.int32())),
        "split": pa.array([r["split"] for r in rows], pa.string()),
        "scorable": pa.array([bool(r["scorable"]) for r in rows], pa.bool_()),
        "note": pa.array([r.get("note", "") for r in rows], pa.string()),
        # text goals whose attributes are named by held-out synonyms (pipeline/world/goals.py); own report split
        "paraphrase": pa.array([bool(r.get("paraphrase", False)) for r in rows], pa.bool_()),
    })


def goal_positions(value) -> np.ndarray:
    """One ``positions`` cell (list of [x, y, z]) -> [K, 3] float64."""
    return np.asarray([list(p) for p in value], np.float64).reshape(-1, 3)
