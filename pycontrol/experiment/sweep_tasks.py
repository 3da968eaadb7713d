"""What a sweep's Dask workers run: the per-worker set-up (:class:`FmuPlugin`, the plant
FMU written and instantiated once per worker and thread) and the tasks (a training, a
point, a batch of cheap points). :mod:`pycontrol.experiment.sweep` submits them."""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
import tempfile
import threading
import time
from pathlib import Path

from distributed.diagnostics.plugin import WorkerPlugin

from pycontrol.errors import ContourError


class SweepError(ContourError):
    """A sweep cannot be run as asked (output folder, cluster)."""


def _message(exc: BaseException) -> str:
    """A failed point's message: a toolkit error's own text, or the exception's type and text."""
    text = str(exc) or repr(exc)
    return text if isinstance(exc, ContourError) else f"{type(exc).__name__}: {text}"

_worker_fmus: dict = {}
_worker_files: dict = {}
_worker_lock = threading.Lock()
_worker_opened: list = []  # (sha256, thread) of each FMU instantiated in this process


def worker_state() -> dict:
    """What this worker process has set up (for tests): ``fmus`` (SHA-256 of the FMUs its
    plugins wrote) and ``opened`` (how many times it instantiated one)."""
    return {"fmus": sorted(_worker_files), "opened": len(_worker_opened)}


def _given(value):
    """A task whose result is its argument (a cached network): held in the task's
    definition, it is recomputed wherever it is lost."""
    return value


class FmuPlugin(WorkerPlugin):
    """The per-worker set-up of a sweep (a :class:`distributed.WorkerPlugin`): the plant
    FMU's bytes reach every worker once, present and joining ones alike, are checked
    against their SHA-256 and written to a temporary file; :func:`worker_fmu` then opens
    one :class:`pycontrol.plant.Fmu` per thread, instantiated once and reused (reset) by
    every point that thread runs, and ``teardown`` closes them and removes the file."""

    #: a worker that has this FMU's plugin already (an earlier sweep on the same cluster)
    #: keeps it, and its instantiated FMUs
    idempotent = True

    def __init__(self, data: bytes, sha256: str):
        self.data, self.sha256 = data, sha256

    @property
    def name(self) -> str:
        return f"pycontrol-fmu-{self.sha256[:16]}"

    def setup(self, worker=None):
        if hashlib.sha256(self.data).hexdigest() != self.sha256:
            raise SweepError(f"the FMU bytes this worker received do not match SHA-256 {self.sha256[:16]}")
        with _worker_lock:
            if self.sha256 not in _worker_files:
                folder = tempfile.mkdtemp(prefix="pycontrol-worker-fmu-")
                (Path(folder) / "plant.fmu").write_bytes(self.data)
                _worker_files[self.sha256] = folder

    def teardown(self, worker=None):
        with _worker_lock:
            folder = _worker_files.pop(self.sha256, None)
            for slot in [s for s in _worker_fmus if s[0] == self.sha256]:
                _worker_fmus.pop(slot).close()
        if folder:
            shutil.rmtree(folder, ignore_errors=True)


def worker_fmu(sha256: str):
    """The open :class:`pycontrol.plant.Fmu` of the FMU :class:`FmuPlugin` set up in this
    worker process, for this thread: opened on first use, then reused."""
    import atexit

    from pycontrol.plant import Fmu

    slot = (sha256, threading.get_ident())
    with _worker_lock:
        fmu = _worker_fmus.get(slot)
        if fmu is None:
            folder = _worker_files.get(sha256)
            if folder is None:
                raise SweepError(f"no FMU {sha256[:16]} set up on this worker (its plugin did not run)")
            fmu = _worker_fmus[slot] = Fmu(Path(folder) / "plant.fmu")
            _worker_opened.append(slot)
            atexit.register(fmu.close)
    return fmu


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


def _train_task(scenario, controller: str, key: str, files: dict[str, bytes], fmu_sha256: str) -> dict:
    """Train one network on a worker; returns ``{"key", "network", "summary"}`` or, when the
    training fails, ``{"key", "error"}``."""
    from pycontrol.experiment.runner import Session
    from pycontrol.experiment.stages import entry_of, train

    fmu = worker_fmu(fmu_sha256)
    with _point_folder(files) as folder:
        try:
            request = Session(scenario, base_dir=folder / "base", fmu=fmu).training_requests()[controller]
            if request.key() != key:
                raise SweepError(f"this worker's training key for {controller} is {request.key()[:16]}, the client's "
                                 f"{key[:16]}: the worker runs other pycontrol code or libraries than the client")
            return {"key": key, **entry_of(train(request, fmu=fmu))}
        except Exception as exc:  # noqa: BLE001 (the task boundary: the points record it)
            return {"key": key, "error": f"training failed on a worker: {type(exc).__name__}: {exc}"}


def _run_point(fmu, scenario, files: dict[str, bytes], folder: str | None, point_files: str, trained: dict) -> dict:
    """One point: its summary and ``seconds`` (the runner's own work: run and files), and
    its output files as bytes (or, with ``folder``, written into that folder, emptied
    first), or ``{"error"}`` when the toolkit refuses the point (:class:`ContourError`)."""
    from pycontrol.experiment.runner import run_scenario

    began = time.perf_counter()
    with _point_folder(files) as work:
        try:
            result = run_scenario(scenario, base_dir=work / "base", fmu=fmu, trained=trained)
        except ContourError as exc:
            return {"error": str(exc), "seconds": time.perf_counter() - began}
        target = Path(folder) if folder is not None else work / "out"
        if folder is not None:
            shutil.rmtree(target, ignore_errors=True)
        summary = result.summary()
        if point_files == "summary":
            target.mkdir(parents=True, exist_ok=True)
            (target / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")
            written = [target / "summary.json"]
        else:
            written = result.write(target)
        out = {"summary": summary}
        if folder is None:
            out["files"] = {p.relative_to(target).as_posix(): p.read_bytes() for p in written}
        out["seconds"] = time.perf_counter() - began
        return out


def _point_task(scenario, files: dict[str, bytes], fmu_sha256: str, folder: str | None, point_files: str,
                *networks: dict) -> dict:
    """Run one point that uses trained networks (the results of training tasks)."""
    from pycontrol.experiment.stages import from_entry

    trained = {}
    for entry in networks:
        trained[entry["key"]] = ContourError(entry["error"]) if "error" in entry else \
            from_entry(entry, entry["key"], where=f"network {entry['key'][:16]}")
    return _run_point(worker_fmu(fmu_sha256), scenario, files, folder, point_files, trained)


def _batch_task(items: list, fmu_sha256: str, point_files: str) -> list[dict]:
    """Run several points that need no training, one after the other, in one task (cheap
    points: one scheduler round trip for all of them); ``items`` are (scenario, files,
    folder). Each point's result as :func:`_run_point`; anything but a
    :class:`ContourError` is recorded with its type (the other points go on)."""
    fmu = worker_fmu(fmu_sha256)
    out = []
    for scenario, files, folder in items:
        began = time.perf_counter()
        try:
            out.append(_run_point(fmu, scenario, files, folder, point_files, {}))
        except Exception as exc:  # noqa: BLE001 (a failed point is recorded; the others go on)
            out.append({"error": _message(exc), "seconds": time.perf_counter() - began})
    return out
