"""One protocol for everything learned or taught: networks, tables, identified models.

Each kind of artifact is a class with a format tag (:attr:`Artifact.FORMAT`, written into
its file as ``"format"``) and a readable name (:attr:`Artifact.KIND`). It turns into JSON
and back (:meth:`Artifact.to_dict`, :meth:`Artifact.from_dict`), saves itself as one
JSON file (:meth:`Artifact.save`), and says where it holds: its training envelope's
:meth:`Artifact.coverage` of a motion, or None where it has none. One loader reads every kind (:func:`pycontrol.control.artifacts.load_artifact`,
which dispatches on the tag); the registry builds the controllers from what it returns.

JSON, not pickles: a file is data a reader can check, from any tool.
"""

from __future__ import annotations

import json
from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar

from pycontrol.errors import ContourError


class ArtifactError(ContourError):
    """A file or record is not the artifact expected, or is damaged."""


class Artifact(ABC):
    """The protocol (see the module docstring)."""

    #: The format tag, ``"pycontrol.<kind>/<version>"``.
    FORMAT: ClassVar[str]
    #: What it is, for messages ("Gaussian network").
    KIND: ClassVar[str]

    @abstractmethod
    def to_dict(self) -> dict:
        """JSON-ready description, ``"format"`` included."""

    @classmethod
    @abstractmethod
    def from_dict(cls, data: dict, *, where: str):
        """Inverse of :meth:`to_dict`; every problem is reported naming ``where``."""

    def coverage(self, motion):
        """How much of ``motion`` (with ``q, qd, qdd``) lies inside the training envelope
        (:class:`pycontrol.learning.envelope.Coverage`), or None for an artifact without one."""
        return None

    def save(self, path: str | Path) -> Path:
        """Write the artifact to one JSON file (folders made as needed)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n")
        return path


def read_json(path: str | Path) -> dict:
    """The JSON object in ``path``; :class:`ArtifactError` naming the path otherwise."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ArtifactError(f"{path}: cannot read: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{path}: damaged or not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ArtifactError(f"{path}: not a pycontrol artifact (a JSON {type(data).__name__}, not an object)")
    return data


def dispatch(data, kinds: dict[str, type], *, where: str, expect=None):
    """The artifact ``data`` describes, of the class its ``"format"`` names in ``kinds``
    (tag -> class). ``expect``: a class or tuple of classes it must be one of."""
    if not isinstance(data, dict):
        raise ArtifactError(f"{where}: not a pycontrol artifact (expected a JSON object)")
    tag = data.get("format")
    cls = kinds.get(tag)
    if cls is None:
        known = ", ".join(f"{c.KIND} ({t})" for t, c in kinds.items())
        raise ArtifactError(f"{where}: format {tag!r} is not a pycontrol artifact; known: {known}")
    wanted = expect if isinstance(expect, tuple) else (expect,) if expect is not None else ()
    if wanted and not issubclass(cls, wanted):
        raise ArtifactError(f"{where}: is a {cls.KIND} ({tag}), expected "
                            + " or ".join(f"a {c.KIND} ({c.FORMAT})" for c in wanted))
    return cls.from_dict(data, where=where)
