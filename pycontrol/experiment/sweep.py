"""Run a sweep (:mod:`pycontrol.experiment.sweep_spec`) as tasks on Dask distributed.

The task graph, for the points still to compute::

    fmu-<sha>  (the plant FMU's bytes)
      |--> train-<controller>-<key>   one per distinct TrainingRequest.key(): points that
      |        |                      share a training share the task, so it trains once
      |--> point-<name>-<sha> <--+    one per point: run_scenario(..., trained={key: network})

* The FMU reaches the workers as the result of a task holding its bytes (no shared
  folder): each worker writes them to a temporary file once and opens one
  :class:`pycontrol.plant.Fmu` per thread, reused by every task it runs (fmpy objects do
  not pickle). The bytes live in the task's own definition, so a worker that dies with
  them costs only a rerun of that task.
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
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from pycontrol.cache import Cache, atomic_write, digest
from pycontrol.errors import ContourError
from pycontrol.experiment.sweep_spec import SweepPoint, SweepSpec

POINT_FORMAT = "pycontrol.sweep-point/1"
#: The metrics ``sweep.csv`` carries per point and controller (from ``summary.json``).
METRICS = ("e_rms_cart_mm", "contour_err_max_mm", "tau_ratio_max")


class SweepError(ContourError):
    """A sweep cannot be run as asked (output folder, cluster)."""


# --- on the workers ---------------------------------------------------------------------

_worker_fmus: dict = {}
_worker_lock = threading.Lock()


def _given(value):
    """A task whose result is its argument (the FMU's bytes, a cached network): held in the
    task's definition, it is recomputed wherever it is lost."""
    return value


def worker_fmu(data: bytes, sha256: str):
    """The open :class:`pycontrol.plant.Fmu` of these bytes in this worker process and
    thread: written to a temporary file and opened on first use, then reused."""
    import atexit

    from pycontrol.plant import Fmu

    slot = (sha256, threading.get_ident())
    with _worker_lock:
        fmu = _worker_fmus.get(slot)
        if fmu is None:
            if hashlib.sha256(data).hexdigest() != sha256:
                raise SweepError(f"the FMU bytes this worker received do not match SHA-256 {sha256[:16]}")
            folder = tempfile.mkdtemp(prefix="pycontrol-worker-fmu-")
            path = Path(folder) / "plant.fmu"
            path.write_bytes(data)
            fmu = _worker_fmus[slot] = Fmu(path)
            atexit.register(_close_fmu, fmu, folder)
    return fmu


def _close_fmu(fmu, folder: str) -> None:
    fmu.close()
    shutil.rmtree(folder, ignore_errors=True)


@contextlib.contextmanager
def _point_folder(files: dict[str, bytes]):
    """A temporary folder holding the files the scenario names, at their relative paths."""
    with tempfile.TemporaryDirectory(prefix="pycontrol-point-") as folder:
        for name, data in files.items():
            target = Path(folder) / "base" / name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        (Path(folder) / "base").mkdir(exist_ok=True)
        yield Path(folder)


def _train_task(scenario, controller: str, key: str, files: dict[str, bytes], fmu_data: bytes,
                fmu_sha256: str) -> dict:
    """Train one network on a worker; returns ``{"key", "network", "summary"}`` or, when the
    training fails, ``{"key", "error"}``."""
    from pycontrol.experiment.runner import Session
    from pycontrol.experiment.stages import entry_of, train

    fmu = worker_fmu(fmu_data, fmu_sha256)
    with _point_folder(files) as folder:
        try:
            request = Session(scenario, base_dir=folder / "base", fmu=fmu).training_requests()[controller]
            if request.key() != key:
                raise SweepError(f"this worker's training key for {controller} is {request.key()[:16]}, the client's "
                                 f"{key[:16]}: the worker runs other pycontrol code or libraries than the client")
            return {"key": key, **entry_of(train(request, fmu=fmu))}
        except Exception as exc:  # noqa: BLE001 (the task boundary: the points record it)
            return {"key": key, "error": f"training failed on a worker: {type(exc).__name__}: {exc}"}


def _point_task(scenario, files: dict[str, bytes], fmu_data: bytes, fmu_sha256: str, folder: str | None,
                *networks: dict) -> dict:
    """Run one point on a worker; returns its summary and its output files as bytes (or,
    with ``folder``, writes them into that folder, emptied first, and returns the summary
    alone), or ``{"error"}`` when the toolkit refuses the point (:class:`ContourError`;
    anything else is a bug and raises, for Dask to report)."""
    from pycontrol.experiment.runner import run_scenario
    from pycontrol.experiment.stages import from_entry

    fmu = worker_fmu(fmu_data, fmu_sha256)
    trained = {}
    for entry in networks:
        trained[entry["key"]] = ContourError(entry["error"]) if "error" in entry else \
            from_entry(entry, entry["key"], where=f"network {entry['key'][:16]}")
    with _point_folder(files) as work:
        try:
            result = run_scenario(scenario, base_dir=work / "base", fmu=fmu, trained=trained)
        except ContourError as exc:
            return {"error": str(exc)}
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)
            result.write(folder)
            return {"summary": result.summary()}
        out = work / "out"
        written = result.write(out)
        return {"summary": result.summary(),
                "files": {p.relative_to(out).as_posix(): p.read_bytes() for p in written}}


# --- on the client ----------------------------------------------------------------------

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
        try:
            client = Client(scheduler, security=security, timeout="30s")
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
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
    # (the runner's array code slows down markedly)
    with dask.config.set({"distributed.worker.profile.enabled": False,
                          "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None, security=security, silence_logs=40) as cluster, \
            Client(cluster, security=security) as client:
        yield client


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
        ``results`` (``sweep.csv`` and the plots).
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


def inputs_key(point: SweepPoint, files: dict[str, bytes], fmu_sha256: str) -> str:
    """SHA-256 of what a point's results depend on: its validated scenario (a training plan
    file's keys merged in), the bytes of the files it names, the FMU's."""
    return digest({"scenario": point.scenario.model_dump(mode="json"), "fmu_sha256": fmu_sha256,
                   "files": {name: hashlib.sha256(data).hexdigest() for name, data in sorted(files.items())}})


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
    atomic_write(folder / "point.json", (json.dumps(record, indent=1, sort_keys=True) + "\n").encode())
    return record


def sweep_rows(spec: SweepSpec, records: dict[str, dict]) -> list[dict]:
    """One row per point and controller: ``point``, the parameters, ``controller``, the
    :data:`METRICS` (None when missing), ``saturated`` (a torque reached the plant's limit:
    the errors are then the saturation's, not the controller's; None when it failed) and
    ``status`` (``ok`` when it ran, or the error)."""
    rows = []
    for point in spec.points:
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


def _csv_bytes(spec: SweepSpec, rows: list[dict]) -> bytes:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["point", *spec.parameters, "controller", *METRICS, "saturated", "status"],
                            lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: (json.dumps(v) if isinstance(v, list) else "" if v is None else repr(v)
                             if isinstance(v, float) else v) for k, v in row.items()})
    return buffer.getvalue().encode()


def read_sweep_csv(path: str | Path) -> list[dict]:
    """The rows of a ``sweep.csv`` as dicts of strings (numbers as written: ``repr``)."""
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _submit(client, pending: list[SweepPoint], requests: dict, files: dict, fmu_data: bytes, fmu_sha256: str, *,
            cache: Cache | None, log, out: Path | None) -> tuple[dict, dict, dict]:
    """Submit the FMU, training and point tasks (``out``: the workers write each point's
    files into ``out/points/<point>/``; None: they send them). Returns the point futures
    (key -> (future, point)), the training futures (request key -> future) and the new
    trainings (future key -> request)."""
    fmu_future = client.submit(_given, fmu_data, key=f"fmu-{fmu_sha256}", pure=False)
    trainings, new_trainings, futures = {}, {}, {}
    for point in pending:  # a point right after its trainings: points finish (and are kept) as they go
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
                                               fmu_future, fmu_sha256, key=f"train-{controller}-{key}",
                                               pure=False)
                new_trainings[trainings[key].key] = request
        needed = [trainings[r.key()] for r in requests[point.name].values()]
        folder = None if out is None else str(_point_dir(out, point))
        future = client.submit(_point_task, point.scenario, files[point.name], fmu_future, fmu_sha256, folder,
                               *needed, key=f"point-{point.name}-{point.key}", pure=False)
        futures[future.key] = (future, point)
    return futures, trainings, new_trainings


def _message(exc: BaseException) -> str:
    text = str(exc) or repr(exc)
    return text if isinstance(exc, ContourError) else f"{type(exc).__name__}: {text}"


def _progress(total: int, initial: int, show: bool | None):
    from tqdm import tqdm

    disable = not sys.stderr.isatty() if show is None else not show
    return tqdm(total=total, initial=initial, desc="sweep", unit="point", disable=disable, leave=False)


def run_sweep(spec: SweepSpec, *, out: str | Path, fmu_path: str | Path, client=None, scheduler: str | None = None,
              workers: int | None = None, security=None, resume: bool = False, cache: Cache | None = None,
              progress: bool | None = None, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run every point of ``spec`` on Dask and write ``DIR/sweep.csv``, ``DIR/points/``, the plots.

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

    began = time.perf_counter()
    out = Path(out)
    points_dir = out / "points"
    if not resume and points_dir.is_dir() and any(points_dir.iterdir()):
        raise SweepError(f"{out} already holds a sweep's points: --resume continues it; or choose another --out")
    fmu_data = Path(fmu_path).read_bytes()
    fmu_sha256 = file_digest(fmu_path)
    files = {p.name: _files_of(p.scenario, spec.base_dir) for p in spec.points}
    keys = {p.name: inputs_key(p, files[p.name], fmu_sha256) for p in spec.points}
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
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(scheduler=scheduler, workers=workers, security=security))
        from distributed import LocalCluster

        local = isinstance(getattr(client, "cluster", None), LocalCluster)  # its workers share this disk
        futures, trainings, new_trainings = _submit(client, pending, requests, files, fmu_data, fmu_sha256,
                                                    cache=cache, log=log, out=out.resolve() if local else None)
        from distributed import as_completed

        with _progress(len(spec.points), len(records), progress) as bar:
            for future in as_completed([f for f, _ in futures.values()] + list(trainings.values())):
                if future.key in new_trainings:  # a new training: into the client's cache
                    entry = future.result() if future.status == "finished" else None
                    if cache is not None and entry is not None and "error" not in entry:
                        with cache.lock("networks", entry["key"]):
                            cache.put_json("networks", entry["key"], {k: entry[k] for k in ("network", "summary")},
                                           record=new_trainings[future.key].inputs())
                    continue
                if future.key not in futures:
                    continue
                _, point = futures[future.key]
                try:
                    result = future.result()
                except Exception as exc:  # noqa: BLE001 (a failed point is recorded; the others go on)
                    result = {"error": _message(exc)}
                if "error" in result:
                    records[point.name] = _write_point(out, point, keys[point.name], summary=None, files={},
                                                       error=result["error"])
                else:
                    records[point.name] = _write_point(out, point, keys[point.name], summary=result["summary"],
                                                       files=result.get("files"), error=None)
                computed.append(point.name)
                bar.update(1)
                bar.set_postfix_str(point.name)
                if log:
                    log(f"{point.label()}: " + (records[point.name]["error"] or "done"))
    result = SweepResult(spec=spec, out=out, records=records, computed=computed)
    result.seconds["points"] = time.perf_counter() - began
    result.files = write_results(result)
    result.seconds["results"] = time.perf_counter() - began - result.seconds["points"]
    return result


def write_results(result: SweepResult) -> list[Path]:
    """``sweep.csv`` (atomically) and the plots of error against the swept parameters."""
    from pycontrol.experiment.sweep_plots import sweep_figures

    rows = result.rows()
    written = [atomic_write(result.out / "sweep.csv", _csv_bytes(result.spec, rows))]
    for name, figure in sweep_figures(result.spec, rows).items():
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=120)
        written.append(atomic_write(result.out / f"{name}.png", buffer.getvalue()))
    return written
