"""A content-keyed cache on disk: results stored under a hash of everything they depend on.

Used for the default plant FMU (keyed by its sources), compiled fit kernels and trained
networks with their teaching patterns (keyed by the FMU's bytes, the plant, the model, the
training plan, ... see :mod:`pycontrol.experiment.stages`). An entry is two files in
``ROOT/<kind>/``: ``<key><suffix>``, the data, and ``<key>.json``, its manifest (format,
key, size and SHA-256 of the data, and a readable record of what the key was made of).

* Writes are atomic: each file goes to a temporary name in the same folder and is renamed
  into place (:func:`atomic_write`), data before manifest, so a reader sees a whole entry
  or none, even with several processes (pytest-xdist, Dask workers) writing the same key.
* Computing an entry is serialized across processes by :meth:`Cache.lock` (an advisory
  ``flock`` on ``<key>.lock``): two runs that need the same network or kernel at once
  compute it once; the second waits, then finds the entry.
* Every entry is verified on load: a missing, truncated or altered file fails the size or
  hash check, is reported (``log``) and removed; the caller recomputes it. Nothing read
  from the cache is unpickled: data are JSON, NumPy ``.npz`` without pickles, or FMU zips.

The root is ``$PYCONTROL_CACHE``, else ``$XDG_CACHE_HOME/pycontrol``, else
``~/.cache/pycontrol`` (:func:`default_root`); nothing global: callers pass a
:class:`Cache` (or None for no cache) to what uses it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from contextlib import contextmanager, nullcontext
from contextvars import ContextVar
from pathlib import Path
from typing import Callable, Iterator

FORMAT = "pycontrol.cache/1"
#: Data-file suffix of the JSON entries (:meth:`Cache.put_json`, :meth:`Cache.get_json`).
JSON_SUFFIX = ".data.json"


def default_root() -> Path:
    """The cache folder the environment names (see the module docstring)."""
    if os.environ.get("PYCONTROL_CACHE"):
        return Path(os.environ["PYCONTROL_CACHE"]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "pycontrol"


def canonical_json(value) -> bytes:
    """Deterministic JSON bytes of ``value`` (sorted keys, shortest float repr); refuses
    non-finite floats, which JSON cannot carry."""
    def check(v):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"non-finite number {v!r} in a cache key")
        if isinstance(v, dict):
            for item in v.values():
                check(item)
        elif isinstance(v, (list, tuple)):
            for item in v:
                check(item)
    check(value)
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def digest(value) -> str:
    """SHA-256 (hex) of :func:`canonical_json` of ``value``."""
    return hashlib.sha256(canonical_json(value)).hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class Cache:
    """Entries under ``root`` (see the module docstring).

    Parameters
    ----------
    root : the cache folder; default :func:`default_root`.
    """

    def __init__(self, root: str | Path | None = None):
        self.root = Path(root).expanduser() if root is not None else default_root()

    def __repr__(self) -> str:
        return f"Cache({str(self.root)!r})"

    def _files(self, kind: str, key: str, suffix: str) -> tuple[Path, Path]:
        if not key or any(c not in "0123456789abcdef" for c in key):
            raise ValueError(f"cache key must be a hex digest, got {key!r}")
        folder = self.root / kind
        return folder / f"{key}{suffix}", folder / f"{key}.json"

    @contextmanager
    def lock(self, kind: str, key: str):
        """Hold an exclusive lock on entry ``kind/key`` (across processes on this machine)
        for the ``with`` block: look the entry up and compute it inside, so it is computed
        once. Where ``flock`` is missing (not POSIX) the block runs unlocked."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - Windows
            yield
            return
        folder = self._files(kind, key, "")[0].parent
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / f"{key}.lock", "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def put(self, kind: str, key: str, data: bytes, *, suffix: str, record: dict | None = None) -> Path:
        """Store ``data`` as entry ``kind/key``; ``record`` (JSON) says what it was made from.
        Returns the data file's path."""
        data_path, manifest = self._files(kind, key, suffix)
        atomic_write(data_path, data)
        atomic_write(manifest, json.dumps({"format": FORMAT, "kind": kind, "key": key, "suffix": suffix,
                                           "size": len(data), "sha256": hashlib.sha256(data).hexdigest(),
                                           "record": record or {}}, indent=1, sort_keys=True).encode())
        return data_path

    def get(self, kind: str, key: str, *, suffix: str, log: Callable[[str], None] | None = None) -> Path | None:
        """The data file of entry ``kind/key`` after verifying it, or None when there is no
        such entry or it fails verification (reported through ``log`` and removed)."""
        data_path, manifest = self._files(kind, key, suffix)
        if not manifest.exists() and not data_path.exists():
            return None
        problem = self._verify(data_path, manifest, kind, key, suffix)
        if problem is None:
            return data_path
        if log is not None:
            log(f"cache entry {kind}/{key[:16]} is unusable ({problem}): removed, computing it again")
        for p in (manifest, data_path):
            p.unlink(missing_ok=True)
        return None

    @staticmethod
    def _verify(data_path: Path, manifest: Path, kind: str, key: str, suffix: str) -> str | None:
        try:
            meta = json.loads(manifest.read_text())
        except FileNotFoundError:
            return "its manifest is missing"
        except (OSError, ValueError) as exc:
            return f"unreadable manifest: {exc}"
        expected = {"format": FORMAT, "kind": kind, "key": key, "suffix": suffix}
        if not isinstance(meta, dict) or any(meta.get(k) != v for k, v in expected.items()):
            return "its manifest belongs to another entry or format"
        try:
            size = data_path.stat().st_size
        except FileNotFoundError:
            return "its data file is missing"
        if size != meta.get("size"):
            return f"data is {size} bytes, the manifest says {meta.get('size')} (truncated?)"
        if file_digest(data_path) != meta.get("sha256"):
            return "data does not match its SHA-256 (altered?)"
        return None

    def entries(self) -> list[dict]:
        """Every entry's manifest (``kind``, ``key``, ``suffix``, ``size``, ``sha256``,
        ``record``; ``manifest``: its path), sorted by kind and key; a manifest that cannot
        be read is listed with ``problem`` set (:meth:`verify` says more)."""
        out = []
        if not self.root.is_dir():
            return out
        for manifest in sorted(self.root.glob("*/*.json")):
            if manifest.name.endswith(JSON_SUFFIX):
                continue  # the data file of a JSON entry
            kind, key = manifest.parent.name, manifest.name.removesuffix(".json")
            try:
                meta = json.loads(manifest.read_text())
                if not isinstance(meta, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as exc:
                meta = {"problem": f"unreadable manifest: {exc}"}
            out.append({"record": {}, "size": 0, "suffix": "", **meta, "kind": kind, "key": key,
                        "manifest": manifest})
        return out

    def verify(self, *, remove: bool = False) -> list[tuple[str, str, str]]:
        """``(kind, key, problem)`` of every entry that fails the check made on load (size
        and SHA-256 of its data against its manifest), and of every data file without a
        manifest; with ``remove``, such entries are removed (as a load would)."""
        problems = []
        seen = set()
        for entry in self.entries():
            kind, key, suffix = entry["kind"], entry["key"], entry.get("suffix", "")
            data_path = entry["manifest"].with_name(f"{key}{suffix}")
            seen.add(data_path)
            problem = entry.get("problem") or self._verify(data_path, entry["manifest"], kind, key, suffix)
            if problem is not None:
                problems.append((kind, key, problem))
                if remove:
                    for p in (entry["manifest"], data_path):
                        p.unlink(missing_ok=True)
        if self.root.is_dir():
            for data_path in sorted(self.root.glob("*/*")):
                name = data_path.name
                if data_path in seen or name.endswith((".lock", ".part")) or name.startswith(".") or \
                        (name.endswith(".json") and not name.endswith(JSON_SUFFIX)) or not data_path.is_file():
                    continue
                key = name.split(".", 1)[0]
                if not data_path.with_name(f"{key}.json").exists():
                    problems.append((data_path.parent.name, key, "its manifest is missing"))
                    if remove:
                        data_path.unlink(missing_ok=True)
        return problems

    def clear(self, kind: str | None = None) -> int:
        """Remove every entry (of ``kind`` only, if given): its data, manifest and lock
        files, nothing else (a folder that is not a cache loses nothing but entries);
        returns how many were removed."""
        count = 0
        for entry in self.entries():
            if kind is not None and entry["kind"] != kind:
                continue
            manifest, key = entry["manifest"], entry["key"]
            for p in (manifest.with_name(f"{key}{entry.get('suffix', '')}"), manifest.with_name(f"{key}.lock"),
                      manifest):
                p.unlink(missing_ok=True)
            count += 1
            try:
                manifest.parent.rmdir()  # once empty
            except OSError:
                pass
        return count

    def holds_json(self, kind: str, key: str) -> bool:
        """Whether JSON entry ``kind/key`` is present and verifies (without parsing it)."""
        return self.get(kind, key, suffix=JSON_SUFFIX) is not None

    def get_json(self, kind: str, key: str, *, log: Callable[[str], None] | None = None):
        """The JSON value of entry ``kind/key`` (verified), or None."""
        path = self.get(kind, key, suffix=JSON_SUFFIX, log=log)
        return None if path is None else json.loads(path.read_bytes())

    def put_json(self, kind: str, key: str, value, *, record: dict | None = None) -> Path:
        """Store a JSON value as entry ``kind/key``."""
        return self.put(kind, key, json.dumps(value, sort_keys=True, allow_nan=False).encode(),
                        suffix=JSON_SUFFIX, record=record)


_current: ContextVar["Cache | None"] = ContextVar("pycontrol_cache", default=None)


@contextmanager
def using(cache: "Cache | None") -> Iterator[None]:
    """Make ``cache`` the one :func:`current` returns in this context (the CLI's ``--cache``
    and the API's ``cache=`` pass it so to what has no cache argument of its own: the
    compiled kernels, :func:`pycontrol.kernels.compiled`). None leaves the default."""
    token = _current.set(cache)
    try:
        yield
    finally:
        _current.reset(token)


def current() -> "Cache":
    """The cache :func:`using` set in this context, else ``Cache()`` (the environment's)."""
    cache = _current.get()
    return cache if cache is not None else Cache()


def locked(cache: Cache | None, kind: str, key: str):
    """``cache.lock(kind, key)``, or a context that does nothing when ``cache`` is None."""
    return nullcontext() if cache is None else cache.lock(kind, key)
