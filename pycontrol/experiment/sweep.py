"""Run a sweep (:mod:`pycontrol.experiment.sweep_spec`) as tasks on Dask distributed.

The task graph, for the points still to compute::

    FmuPlugin   (a WorkerPlugin: the plant FMU's bytes, set up once on every worker)
    train-<controller>-<key>      one per distinct TrainingRequest.key(): points that
      |                           share a training share the task, so it trains once
      +--> point-<name>-<sha>     one per point that uses networks: run_scenario(..., trained=...)
    point-<first>-<last>-<sha>    cheap points (no training), several to a task

* The FMU reaches the workers through :class:`FmuPlugin` (no shared folder): each worker,
  present or joining later, writes its bytes to a temporary file once and opens one
  :class:`pycontrol.plant.Fmu` per thread, instantiated once and reused by every point it
  runs (fmpy objects do not pickle). The plugin lives on the scheduler, so a worker that
  dies and is replaced gets it again.
* A training task returns the network as JSON (:func:`pycontrol.experiment.stages.entry_of`);
  networks already in the client's cache (``--cache``) are not trained again, and new ones
  are stored there as they arrive. Workers keep no cache of their own.
* A point task returns the point's summary and the files of
  :meth:`~pycontrol.experiment.runner.ScenarioResult.write` as bytes; the client writes them
  under ``DIR/points/<point>/`` and then, atomically, ``point.json``, the record that the
  point is done. Workers of a :class:`distributed.LocalCluster` (this machine, the
  default) write the files there themselves and return only the summary: no copy of the
  point's files through Dask and no second write.
  ``--resume`` keeps every point whose record was made from the same inputs
  (:func:`inputs_key`: its scenario, the files it names, the FMU) and computes the others.
* A worker that dies costs a retry of its task elsewhere (Dask's scheduler); the result is
  the same, as every stage is deterministic. A point that fails (its trajectory, its plant,
  a training, even a worker killed by it too often) is recorded with the message, and the
  other points go on.
* Cheap points (no training) are grouped several to a task, sized by the cost of the
  first points measured on the workers (:func:`batch_size`), and submitted as earlier
  tasks finish (a bounded number in flight). The FMU reaches each worker once, through a
  :class:`FmuPlugin` (a ``WorkerPlugin``), and each worker thread instantiates it once.
* ``sweep.csv`` grows as points finish (rows appended and flushed after each record) and
  is rewritten in point order at the end.

Everything read back from ``DIR`` is JSON; nothing received is unpickled by this module
(Dask's own messages between client and workers are its business: run workers you trust).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pycontrol.cache import Cache, atomic_write, digest
from pycontrol.errors import ContourError
from pycontrol.experiment.sweep_spec import SweepPoint, SweepSpec
from pycontrol.experiment.sweep_tasks import (FmuPlugin, SweepError, _batch_task, _given, _message, _point_task,
                                              _train_task)

POINT_FORMAT = "pycontrol.sweep-point/1"
#: The metrics ``sweep.csv`` carries per point and controller (from ``summary.json``).
METRICS = ("e_rms_cart_mm", "contour_err_max_mm", "tau_ratio_max")


# --- on the client ----------------------------------------------------------------------

#: Dask's periodic work on a local cluster, made rarer: the event loops' tick check (20 ms:
#: it only detects a blocked loop), the system monitor (500 ms: the dashboard's figures),
#: the nannies' memory check of their workers (100 ms) and work stealing (the sweep sizes
#: and tops up its tasks itself). Each runs in this process too (the scheduler's, the
#: nannies' and the client's loop), whose CPU time the workers' cores lose; with these
#: settings it is about half of what Dask's defaults cost (``bench/sweep.py`` prints it).
QUIET_LOCAL_CLUSTER = {"distributed.admin.tick.interval": "1s", "distributed.admin.system-monitor.interval": "2s",
                       "distributed.worker.memory.monitor-interval": "500ms",
                       "distributed.scheduler.work-stealing": False}


@contextlib.contextmanager
def dask_client(*, scheduler: str | None = None, workers: int | None = None, security=None):
    """A :class:`distributed.Client`: of the cluster at ``scheduler`` (``tcp://HOST:PORT``,
    or ``tls://`` with a :class:`distributed.security.Security`), else of a
    :class:`distributed.LocalCluster` of ``workers`` processes (default: the CPU count),
    one thread each, on 127.0.0.1, closed on exit."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise SweepError("--workers is for the local cluster; an existing cluster (--scheduler) has its own")
        client = _connect(scheduler, security)
        with client:
            yield client
        return
    if workers is not None and workers < 1:
        raise SweepError(f"--workers {workers}: needs at least 1")
    n = workers or os.cpu_count() or 1
    # no statistical profiler in the workers: it samples every thread's stack each 10 ms,
    # a cost to the plant's per-step Python loop (nothing here reads its profiles); and not
    # the nanny's MALLOC_TRIM_THRESHOLD_=65536: setting it turns off glibc's dynamic mmap
    # threshold, so every NumPy array above 128 KiB is mapped and page-faulted afresh
    # (the runner's array code slows down markedly). Its processes log CRITICAL alone: what
    # fails in a task or kills a worker reaches the sweep through its futures (and is
    # recorded), while closing a cluster can race a worker's heartbeat against the closed
    # scheduler, which Dask logs as an error with a traceback. The scheduler, the nannies and
    # the client share this process, which competes for the cores with the workers: its
    # periodic work is made rarer (QUIET_LOCAL_CLUSTER). No dashboard; the scheduler's HTTP
    # server, which Dask starts anyway (health, metrics), goes to a free loopback port rather
    # than the dashboard's 8787, so sweeps side by side, or a user's own dashboard, don't collide
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                          **QUIET_LOCAL_CLUSTER}), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                         security=security, silence_logs=50) as cluster, \
            Client(cluster, security=security) as client:
        yield client


def _connect(scheduler: str, security=None):
    """A :class:`distributed.Client` of the scheduler at ``scheduler``, with ``security``
    or else the TLS settings of the Dask configuration (``distributed.comm.tls.*``: the
    environment's ``DASK_DISTRIBUTED__COMM__TLS__...`` or a YAML file in ``DASK_CONFIG``),
    waiting at most ``distributed.comm.timeouts.connect``; raises :class:`SweepError`
    saying why it cannot connect: no client certificate for ``tls://``, or a plain
    ``tcp://`` connection to a port that speaks TLS."""
    import dask
    from distributed import Client
    from distributed.security import Security

    security = security if security is not None else Security()
    scheme, _, rest = scheduler.rpartition("://")
    scheme = scheme or "tcp"
    settings = ("distributed.comm.tls.ca-file, distributed.comm.tls.client.cert and .client.key in the Dask "
                "configuration (DASK_DISTRIBUTED__COMM__TLS__CA_FILE, DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT, "
                "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY; docs/clusters.md)")
    if scheme == "tls" and not (security.tls_ca_file and security.tls_client_cert):
        missing = " and ".join(n for n, v in (("no CA file", security.tls_ca_file),
                                              ("no client certificate", security.tls_client_cert)) if not v)
        raise SweepError(f"--scheduler {scheduler}: {missing} configured; a TLS scheduler admits only clients "
                         f"with a certificate of its CA: set {settings}")
    timeout = dask.config.get("distributed.comm.timeouts.connect")
    try:
        return Client(scheduler, security=security, timeout=timeout)
    except (OSError, TimeoutError, RuntimeError) as exc:
        reason = f"cannot connect to the Dask scheduler at {scheduler}: {exc}"
        if scheme == "tcp" and _speaks_tls(rest):
            reason += (f"; that port speaks TLS: the scheduler refuses plain tcp:// connections; use "
                       f"tls://{rest} with {settings}")
        raise SweepError(reason) from None


def _speaks_tls(address: str, timeout: float = 5.0) -> bool:
    """Whether ``HOST:PORT`` answers a TLS handshake (a server certificate or a TLS alert;
    a Dask ``tcp://`` listener answers neither)."""
    import socket
    import ssl

    host, _, port = address.rpartition(":")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname, context.verify_mode = False, ssl.CERT_NONE
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout) as raw, \
                context.wrap_socket(raw) as tls:
            return tls.getpeercert(binary_form=True) is not None
    except ssl.SSLError as exc:
        return "ALERT" in str(exc).upper()
    except (OSError, ValueError):
        return False


def _files_of(scenario, base_dir: Path) -> dict[str, bytes]:
    """The files a scenario names (CSV paths, saved networks), relative name -> bytes."""
    names = [spec.file for spec in (scenario.path, scenario.training and scenario.training.path)
             if spec is not None and spec.kind == "csv"]
    names += list(scenario.controllers.networks.values())
    out = {}
    for name in names:
        relative = Path(name)
        if relative.is_absolute() or ".." in relative.parts:
            raise SweepError(f"{name!r}: a sweep ships the files its scenario names to the workers; name them "
                             "by a path below the sweep file's folder")
        out[relative.as_posix()] = (base_dir / relative).read_bytes()
    return out


@dataclass
class SweepResult:
    """What a sweep run did.

    Attributes
    ----------
    spec : the sweep.
    out : its output folder.
    records : point name -> its record (``point.json``), for every point.
    computed : the points computed by this run (the others were resumed).
    files : ``sweep.csv`` and the plots written.
    seconds : wall times [s]: ``points`` (from the start to the last point recorded),
        ``results`` (``sweep.csv`` and the plots), ``runner`` (the runner's own work in
        the points computed, as measured inside the tasks on the workers: running the
        point and writing its files; the wall time beyond it is what Dask and the
        client add); and ``client_cpu``, this process's CPU time [s] over ``points`` (the
        client's, and a local cluster's scheduler and nannies').
    """

    spec: SweepSpec
    out: Path
    records: dict[str, dict]
    computed: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)

    @property
    def failed(self) -> list[str]:
        """The points that failed or have a failed controller."""
        return [name for name, r in self.records.items() if r["error"] is not None
                or any("error" in c for c in r["summary"]["controllers"].values())]

    def rows(self) -> list[dict]:
        """The rows of ``sweep.csv``: one per point and controller."""
        return sweep_rows(self.spec, self.records)


def _point_dir(out: Path, point: SweepPoint) -> Path:
    return out / "points" / point.name


def _record_path(out: Path, point: SweepPoint) -> Path:
    return _point_dir(out, point) / "point.json"


def inputs_key(point: SweepPoint, files: dict[str, bytes], fmu_sha256: str, point_files: str = "all") -> str:
    """SHA-256 of what a point's results depend on: its validated scenario (a training plan
    file's keys merged in), the bytes of the files it names, the FMU's (and which files a
    point writes, ``[sweep] point_files``, when not all)."""
    inputs = {"scenario": point.scenario.model_dump(mode="json"), "fmu_sha256": fmu_sha256,
              "files": {name: hashlib.sha256(data).hexdigest() for name, data in sorted(files.items())}}
    if point_files != "all":
        inputs["point_files"] = point_files
    return digest(inputs)


def _read_record(out: Path, point: SweepPoint, key: str) -> dict | None:
    """The point's record when it is whole and was made from these inputs (``key``:
    :func:`inputs_key`), else None."""
    try:
        record = json.loads(_record_path(out, point).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("format") != POINT_FORMAT or record.get("inputs_sha256") != key:
        return None
    return record


def _write_point(out: Path, point: SweepPoint, key: str, *, summary: dict | None, files: dict[str, bytes] | None,
                 error: str | None) -> dict:
    """The point's files (None: a local worker wrote them there), then its record
    (atomically, last: the point is done when it exists; a run stopped before leaves no
    record, and the point is computed again)."""
    folder = _point_dir(out, point)
    if files is not None:
        shutil.rmtree(folder, ignore_errors=True)
    for name, data in (files or {}).items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    record = {"format": POINT_FORMAT, "point": point.name, "values": point.values, "inputs_sha256": key,
              "error": error, "summary": summary,
              "controllers": list(point.scenario.controllers.compare)}
    _replace(folder / "point.json", (json.dumps(record, indent=1, sort_keys=True) + "\n").encode())
    return record


def _replace(path: Path, data: bytes) -> None:
    """Write ``path`` whole or not at all, as seen by any process (a temporary file and a
    rename), without :func:`~pycontrol.cache.atomic_write`'s fsync (a few ms per point: a
    record that a power cut leaves torn is not valid JSON, and the point is computed again)."""
    tmp = path.with_name(f".{path.name}.part")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp.write_bytes(data)
    os.replace(tmp, path)


def sweep_rows(spec: SweepSpec, records: dict[str, dict], *, only_done: bool = False) -> list[dict]:
    """One row per point and controller: ``point``, the parameters, ``controller``, the
    :data:`METRICS` (None when missing), ``saturated`` (a torque reached the plant's limit:
    the errors are then the saturation's, not the controller's; None when it failed) and
    ``status`` (``ok`` when it ran, or the error). ``only_done``: the points of ``records``
    alone (else every point of the sweep must have its record)."""
    rows = []
    for point in spec.points:
        if only_done and point.name not in records:
            continue
        record = records[point.name]
        for controller in record["controllers"]:
            row = {"point": point.name, **{k: point.values[k] for k in spec.parameters}, "controller": controller}
            metrics = None if record["summary"] is None else record["summary"]["controllers"][controller]
            if record["error"] is not None:
                row.update({m: None for m in METRICS}, saturated=None, status=record["error"])
            elif "error" in metrics:
                row.update({m: None for m in METRICS}, saturated=None, status=metrics["error"])
            else:
                row.update({m: metrics[m] for m in METRICS}, saturated=bool(metrics.get("saturated")), status="ok")
            rows.append(row)
    return rows


def csv_columns(spec: SweepSpec) -> list[str]:
    """The columns of ``sweep.csv``, in order."""
    return ["point", *spec.parameters, "controller", *METRICS, "saturated", "status"]


def _csv_bytes(spec: SweepSpec, rows: list[dict], *, header: bool = True) -> bytes:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=csv_columns(spec), lineterminator="\n")
    if header:
        writer.writeheader()
    for row in rows:
        writer.writerow({k: (json.dumps(v) if isinstance(v, list) else "" if v is None else repr(v)
                             if isinstance(v, float) else v) for k, v in row.items()})
    return buffer.getvalue().encode()


def read_sweep_csv(path: str | Path) -> list[dict]:
    """The rows of a ``sweep.csv`` as dicts of strings (numbers as written: ``repr``)."""
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


#: A task of cheap points holds about this many seconds of the runner's work (measured
#: from the first points): one scheduler round trip and one result per task, not per point.
TASK_SECONDS = 1.0
#: Tasks of cheap points in flight per worker (the others wait on the client: the scheduler
#: holds a bounded number of tasks, whatever the sweep's size).
IN_FLIGHT_PER_WORKER = 3


#: The progress bar: points done, rate and time left.
BAR_FORMAT = "{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"


def _progress(total: int, initial: int, show: bool | None, file=None):
    from tqdm import tqdm

    disable = not sys.stderr.isatty() if show is None else not show
    return tqdm(total=total, initial=initial, desc="sweep", unit="point", disable=disable, leave=False,
                bar_format=BAR_FORMAT, file=file, mininterval=0.5)


def batch_size(seconds_per_point: float, remaining: int, workers: int) -> int:
    """Points per task: about :data:`TASK_SECONDS` of work, but never so many that the
    remaining points make fewer than two tasks per worker (the last ones balance)."""
    by_cost = max(1, int(TASK_SECONDS / max(seconds_per_point, 1e-3)))
    return max(1, min(by_cost, remaining // (2 * max(workers, 1))))


class _CsvLog:
    """``sweep.csv`` as points finish: the header and the rows of the points already done
    (resumed), then each point's rows appended and flushed as its record is written (an
    interrupted sweep leaves the rows of its finished points on disk); rewritten in point
    order at the end (:func:`write_results`)."""

    def __init__(self, spec: SweepSpec, out: Path, records: dict):
        self.spec = spec
        done = {name: records[name] for name in (p.name for p in spec.points) if name in records}
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "sweep.csv", _csv_bytes(spec, sweep_rows(spec, done, only_done=True)))
        self.handle = open(out / "sweep.csv", "ab")

    def add(self, point: SweepPoint, record: dict) -> None:
        rows = sweep_rows(self.spec, {point.name: record}, only_done=True)
        self.handle.write(_csv_bytes(self.spec, rows, header=False))
        self.handle.flush()

    def close(self) -> None:
        self.handle.close()


def run_sweep(spec: SweepSpec, *, out: str | Path, fmu_path: str | Path, client=None, scheduler: str | None = None,
              workers: int | None = None, security=None, resume: bool = False, cache: Cache | None = None,
              progress: bool | None = None, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run every point of ``spec`` on Dask and write ``DIR/sweep.csv``, ``DIR/points/``, the plots.

    Points that need a training are a task each, after the training task they share;
    the others (cheap points) go in tasks of :func:`batch_size` points, sized by the cost
    of the first points measured on the workers, submitted as earlier ones finish
    (:data:`IN_FLIGHT_PER_WORKER`).

    Parameters
    ----------
    spec : the validated sweep (:func:`pycontrol.experiment.sweep_spec.load_sweep`).
    out : the output folder ``DIR``.
    fmu_path : the plant FMU the points were validated against.
    client : a connected :class:`distributed.Client` to use; else one is made from
        ``scheduler``, ``workers`` and ``security`` (:func:`dask_client`).
    resume : keep the points ``DIR`` already holds (for this sweep and FMU) and compute
        the rest; without it ``DIR`` must hold no points.
    cache : the client's network cache (looked up before training, filled after), or None.
    progress : show a progress bar (default: when stderr is a terminal).
    log : callable taking progress lines.
    """
    from pycontrol.cache import file_digest
    from pycontrol.experiment.runner import Session
    from pycontrol.plant import Fmu

    began, cpu_began = time.perf_counter(), time.process_time()
    out = Path(out)
    points_dir = out / "points"
    if not resume and points_dir.is_dir() and any(points_dir.iterdir()):
        raise SweepError(f"{out} already holds a sweep's points: --resume continues it; or choose another --out")
    fmu_data = Path(fmu_path).read_bytes()
    fmu_sha256 = file_digest(fmu_path)
    point_files = spec.sweep.point_files
    files = {p.name: _files_of(p.scenario, spec.base_dir) for p in spec.points}
    keys = {p.name: inputs_key(p, files[p.name], fmu_sha256, point_files) for p in spec.points}
    records = {}
    if resume:
        for point in spec.points:
            record = _read_record(out, point, keys[point.name])
            if record is not None:
                records[point.name] = record
    pending = [p for p in spec.points if p.name not in records]
    if log:
        log(f"{spec.name}: {len(spec.points)} points, {len(records)} done before, {len(pending)} to compute")
    requests: dict[str, dict] = {}  # point -> controller -> request
    with Fmu(fmu_path) as fmu:
        for point in pending:
            requests[point.name] = Session(point.scenario, base_dir=spec.base_dir, fmu=fmu).training_requests()
    computed = []
    csv_log = _CsvLog(spec, out, records)
    with contextlib.ExitStack() as stack:
        stack.callback(csv_log.close)
        if client is None:
            client = stack.enter_context(dask_client(scheduler=scheduler, workers=workers, security=security))
        from distributed import LocalCluster, as_completed

        local = isinstance(getattr(client, "cluster", None), LocalCluster)  # its workers share this disk
        target = out.resolve() if local else None
        if pending:
            client.register_plugin(FmuPlugin(fmu_data, fmu_sha256))
        n_workers = max(1, len(client.scheduler_info(n_workers=-1)["workers"]))

        def folder_of(point):
            return None if target is None else str(_point_dir(target, point))

        trained_points = [p for p in pending if requests[p.name]]
        cheap = [p for p in pending if not requests[p.name]]
        tasks: dict = {}  # future key -> (future, [points])
        trainings, new_trainings = {}, {}
        for point in trained_points:  # a point right after its trainings: points finish (and are kept) as they go
            for controller, request in requests[point.name].items():
                key = request.key()
                if key in trainings:
                    continue
                entry = None
                if cache is not None:
                    with cache.lock("networks", key):  # not while another process writes it
                        entry = cache.get_json("networks", key, log=log)
                if entry is not None:
                    trainings[key] = client.submit(_given, {"key": key, **entry}, key=f"cached-{key}", pure=False)
                else:
                    trainings[key] = client.submit(_train_task, point.scenario, controller, key, files[point.name],
                                                   fmu_sha256, key=f"train-{controller}-{key}", pure=False)
                    new_trainings[trainings[key].key] = request
            needed = [trainings[r.key()] for r in requests[point.name].values()]
            future = client.submit(_point_task, point.scenario, files[point.name], fmu_sha256, folder_of(point),
                                   point_files, *needed, key=f"point-{point.name}-{point.key}", pure=False)
            tasks[future.key] = (future, [point])
        queue = list(cheap)
        costs: list[float] = []  # seconds of the runner's work per point, as measured on the workers

        def submit_cheap(count: int):
            batch, queue[:] = queue[:count], queue[count:]
            items = [(p.scenario, files[p.name], folder_of(p)) for p in batch]
            tag = batch[0].name if len(batch) == 1 else f"{batch[0].name}-{batch[-1].name}"
            future = client.submit(_batch_task, items, fmu_sha256, point_files,
                                   key=f"point-{tag}-{digest([p.key for p in batch])[:16]}", pure=False)
            tasks[future.key] = (future, batch)
            return future

        stream = as_completed(list(trainings.values()) + [f for f, _ in tasks.values()])
        for _ in range(min(n_workers, len(queue))):  # the first points one per task: their cost sizes the rest
            stream.add(submit_cheap(1))

        def top_up():
            in_flight = sum(1 for _, batch in tasks.values() if not requests[batch[0].name])
            while queue and costs and in_flight < IN_FLIGHT_PER_WORKER * n_workers:
                stream.add(submit_cheap(batch_size(sorted(costs)[len(costs) // 2], len(queue), n_workers)))
                in_flight += 1

        started = time.perf_counter()
        with _progress(len(spec.points), len(records), progress) as bar:
            for future in stream:
                if future.key in new_trainings:  # a new training: into the client's cache
                    entry = future.result() if future.status == "finished" else None
                    if cache is not None and entry is not None and "error" not in entry:
                        with cache.lock("networks", entry["key"]):
                            cache.put_json("networks", entry["key"], {k: entry[k] for k in ("network", "summary")},
                                           record=new_trainings[future.key].inputs())
                    continue
                if future.key not in tasks:
                    continue
                _, batch = tasks.pop(future.key)
                try:
                    results = future.result()
                except Exception as exc:  # noqa: BLE001 (a failed task is recorded; the others go on)
                    results = [{"error": _message(exc)}] * len(batch)
                if isinstance(results, dict):
                    results = [results]
                future.release()
                for point, result in zip(batch, results):
                    if "seconds" in result:
                        costs.append(result["seconds"])
                    if "error" in result:
                        record = _write_point(out, point, keys[point.name], summary=None, files={},
                                              error=result["error"])
                    else:
                        record = _write_point(out, point, keys[point.name], summary=result["summary"],
                                              files=result.get("files"), error=None)
                    records[point.name] = record
                    csv_log.add(point, record)
                    computed.append(point.name)
                    bar.update(1)
                    if log:
                        log(f"{point.label()}: " + (record["error"] or "done")
                            + _rate(len(computed), len(records), len(spec.points), time.perf_counter() - started))
                top_up()
    result = SweepResult(spec=spec, out=out, records=records, computed=computed)
    result.seconds["points"] = time.perf_counter() - began
    result.seconds["client_cpu"] = time.process_time() - cpu_began
    result.seconds["runner"] = sum(costs)
    result.files = write_results(result)
    result.seconds["results"] = time.perf_counter() - began - result.seconds["points"]
    return result


def _rate(computed: int, done: int, total: int, elapsed: float) -> str:
    """`` (done/total, r points/s, t s left)`` for log lines (the bar's figures, where there
    is no bar): the rate of the points computed by this run."""
    if elapsed <= 0 or computed <= 0:
        return f" ({done}/{total})"
    rate = computed / elapsed
    return f" ({done}/{total}, {rate:.3g} points/s, {(total - done) / rate:.0f} s left)"


def write_results(result: SweepResult) -> list[Path]:
    """``sweep.csv`` (atomically), the plots of error against the swept parameters and
    ``index.html``, the page that shows both."""
    from pycontrol.experiment.report_page import write_sweep_page
    from pycontrol.experiment.sweep_plots import sweep_figures

    rows = result.rows()
    written = [atomic_write(result.out / "sweep.csv", _csv_bytes(result.spec, rows))]
    for name, figure in sweep_figures(result.spec, rows).items():
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=120)
        written.append(atomic_write(result.out / f"{name}.png", buffer.getvalue()))
    written.append(write_sweep_page(result.spec, csv_columns(result.spec), rows, result.out, failed=result.failed))
    return written
