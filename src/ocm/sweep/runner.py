"""Run a sweep's points on dask.distributed and keep the results in one Parquet file.

- **Engine.** The points are tasks on a ``dask.distributed`` client: a ``LocalCluster`` by
  default (``workers`` processes of one thread each; every server it starts listens on
  127.0.0.1 only), or the scheduler at ``scheduler`` (an address such as ``tcp://host:8786``;
  a time-out and a message if none answers). Nothing here knows what kind of cluster runs
  the scheduler.
- **File.** One row per point, sorted by ``point``; the file's key-value metadata ``ocm.sweep``
  holds JSON: the validated spec and its digest, the package and model versions, the library
  versions, the host, the start and write times (UTC), the status (running, complete,
  interrupted) and the counts. The file is rewritten whole (to a temporary file, then renamed)
  at most every ``checkpoint_s`` seconds while results arrive and once at the end, so at any
  instant OUT is a valid Parquet file: Ctrl-C (or a kill) leaves the points finished up to the
  last rewrite (all of them for Ctrl-C, which rewrites before it exits).
- **Resume.** A rerun with the same spec and OUT skips the points already in OUT (and reruns
  the failed ones with ``retry_failed``); OUT written by another spec is refused.
- **Determinism.** A point's inputs are fixed when the spec is expanded (:mod:`ocm.sweep.spec`)
  and a point's result depends on nothing else, so the rows (all but ``elapsed_s``) are the
  same whatever the number of workers and the order the points finish in.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import platform
import socket
import time
import uuid
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import ocm
from ocm.errors import DataError, OcmError
from ocm.sweep.menu import MENU, run_point
from ocm.sweep.spec import INTEGER_KEYS, Sweep

META_KEY = b"ocm.sweep"
LIBRARIES = ("numpy", "scipy", "numba", "pydantic", "dask", "distributed", "pyarrow")


def schema(sweep: Sweep) -> pa.Schema:
    """Columns: ``point``, the axes (int64 for integer keys, else float64), every computed item's
    columns (:data:`ocm.sweep.menu.MENU`), ``error`` (null if the point ran clean) and ``elapsed_s``."""
    fields = [pa.field("point", pa.int64(), nullable=False)]
    fields += [pa.field(k, pa.int64() if k in INTEGER_KEYS else pa.float64()) for k in sweep.axis_keys]
    for name in sweep.spec.compute:
        fields += [pa.field(c, t) for c, t in MENU[name].columns.items()]
    fields += [pa.field("error", pa.string()), pa.field("elapsed_s", pa.float64())]
    return pa.schema(fields)


def _utc() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _versions() -> dict:
    out = {"ocm": ocm.__version__, "ocm_model": ocm.MODEL_VERSION, "python": platform.python_version()}
    for lib in LIBRARIES:
        try:
            out[lib] = importlib_metadata.version(lib)
        except importlib_metadata.PackageNotFoundError:
            out[lib] = None
    return out


def sweep_of(meta: dict) -> Sweep:
    """The sweep that wrote a results file (from its metadata)."""
    from ocm.sweep.spec import sweep_from_dict

    return sweep_from_dict(meta["spec"], meta.get("spec_source", "spec"), meta.get("spec_dir"))


def read_results(path: str | Path) -> tuple[pa.Table, dict]:
    """A results file and its ``ocm.sweep`` metadata (DataError if it is not one)."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        raise DataError(f"{path}: a Parquet file without ocm sweep metadata (not written by ocm sweep)")
    return table, json.loads(raw)


@dataclass
class Summary:
    out: Path
    total: int  # points in the spec
    done: int  # rows in OUT
    failed: int  # rows with an error
    ran: int  # points run by this call
    status: str  # complete | interrupted
    wall_s: float


class _Writer:
    """The rows so far and the rewrite of OUT (temporary file, then rename)."""

    def __init__(self, sweep: Sweep, out: Path, rows: list[dict], info: dict, clock, checkpoint_s: float):
        self.sweep, self.out, self.rows, self.info = sweep, out, rows, info
        self.schema, self.clock, self.checkpoint_s = schema(sweep), clock, checkpoint_s
        self.last = None

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if self.last is None or self.clock() - self.last >= self.checkpoint_s:
            self.write("running")

    def write(self, status: str) -> None:
        rows = sorted(self.rows, key=lambda r: r["point"])
        failed = sum(r["error"] is not None for r in rows)
        meta = self.info | {"status": status, "written_utc": _utc(), "points_total": len(self.sweep.points),
                            "points_done": len(rows), "points_failed": failed}
        table = pa.Table.from_pylist(rows, schema=self.schema.with_metadata({META_KEY: json.dumps(meta)}))
        tmp = self.out.with_name(self.out.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.out)
        self.last = self.clock()


def _previous(sweep: Sweep, out: Path, retry_failed: bool) -> list[dict]:
    """Rows of an earlier run of the same spec in OUT (none if OUT does not exist)."""
    if not out.exists():
        return []
    table, meta = read_results(out)
    if meta.get("spec_digest") != sweep.digest:
        raise DataError(f"{out} holds the results of another spec (name {meta.get('spec', {}).get('name')!r}, "
                        f"digest {str(meta.get('spec_digest'))[:12]}; this spec: {sweep.digest[:12]}): "
                        f"choose another --out, or delete the file to start over")
    if table.schema.remove_metadata() != schema(sweep):
        raise DataError(f"{out}: its columns differ from this spec's (written by another ocm version?): "
                        f"choose another --out, or delete the file to start over")
    rows = table.to_pylist()
    return [r for r in rows if not (retry_failed and r["error"] is not None)]


def connect(scheduler: str | None, workers: int | None, processes: bool = True, timeout_s: float = 10.0):
    """(client, cluster or None): the scheduler at ``scheduler``, else a new LocalCluster on 127.0.0.1."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=timeout_s), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise OcmError(f"--scheduler {scheduler}: no dask scheduler answered within {timeout_s:g} s "
                           f"({type(exc).__name__}: {exc}); check the address (e.g. tcp://host:8786) and that "
                           f"the scheduler is running") from None
    n = workers or len(os.sched_getaffinity(0))
    # worker processes talk over TCP on 127.0.0.1; threads in this process (processes=False) in memory.
    # The scheduler's and workers' HTTP servers (health and metrics routes; the dashboard if bokeh is
    # installed) listen on 127.0.0.1 too, on a free port (without an address they take every interface).
    where = {"host": "127.0.0.1"} if processes else {}
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=processes, dashboard_address="127.0.0.1:0",
                           worker_dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR, **where)
    return Client(cluster), cluster


def run(sweep: Sweep, out: str | Path, scheduler: str | None = None, workers: int | None = None,
        processes: bool = True, progress: bool = True, retry_failed: bool = False, checkpoint_s: float = 5.0,
        timeout_s: float = 10.0, point_fn=run_point, clock=time.monotonic, client=None) -> Summary:
    """Run the points of ``sweep`` not yet in ``out`` and write ``out`` (module doc).

    ``client``: an existing ``dask.distributed.Client`` to run on (left open); else one from
    :func:`connect` (``scheduler``, ``workers``, ``processes``, ``timeout_s``), closed at the end.
    ``point_fn(sweep, point) -> row`` computes one point (default :func:`ocm.sweep.menu.run_point`).
    KeyboardInterrupt is re-raised after OUT is rewritten with every finished point."""
    from dask.distributed import as_completed
    from tqdm import tqdm

    t0 = time.perf_counter()
    out = Path(out)
    if out.is_dir():
        raise DataError(f"--out {out}: is a directory; give a .parquet file name")
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = _previous(sweep, out, retry_failed)
    done = {r["point"] for r in rows}
    todo = [p for p in sweep.points if p.index not in done]
    info = {"spec": sweep.spec.model_dump(mode="json"), "spec_source": sweep.source, "spec_dir": str(sweep.base_dir),
            "spec_digest": sweep.digest,
            "design_digest": sweep.design.digest, "versions": _versions(), "host": socket.gethostname(),
            "started_utc": _utc(), "scheduler": scheduler or "LocalCluster"}
    writer = _Writer(sweep, out, rows, info, clock, checkpoint_s)
    summary = Summary(out, len(sweep.points), len(rows), 0, 0, "complete", 0.0)
    if not todo:
        writer.write("complete")
    else:
        own = client is None
        client, cluster = connect(scheduler, workers, processes, timeout_s) if own else (client, None)
        writer.info["workers"] = len(client.scheduler_info()["workers"])
        futures = {}
        bar = tqdm(total=len(sweep.points), initial=len(done), desc="ocm sweep", unit="pt", disable=not progress)
        try:
            shared = client.scatter(sweep, broadcast=True)
            run_id = uuid.uuid4().hex[:8]  # a key per run and point: a rerun never picks up an old result
            for p in todo:
                futures[client.submit(point_fn, shared, p, key=f"ocm-point-{p.index}-{run_id}", pure=False)] = p
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:  # the worker itself failed (e.g. died): the point's row says so
                    row = _failed_row(writer.schema, futures[fut], f"worker: {type(exc).__name__}: {exc}")
                writer.add(row)
                summary.ran += 1
                bar.update()
        except KeyboardInterrupt:
            summary.status = "interrupted"
            raise
        finally:
            bar.close()
            writer.write(summary.status)
            client.cancel(list(futures))
            if own:
                client.close()
            if cluster is not None:
                cluster.close()
    summary.done = len(writer.rows)
    summary.failed = sum(r["error"] is not None for r in writer.rows)
    summary.wall_s = time.perf_counter() - t0
    return summary


def _failed_row(sch: pa.Schema, point, error: str) -> dict:
    row = {name: None for name in sch.names} | {"point": point.index, **point.values}
    return row | {"error": error}
