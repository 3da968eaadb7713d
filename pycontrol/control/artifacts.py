"""The one loader of saved artifacts: every kind of :mod:`pycontrol.learning.artifact`.

:data:`KINDS` maps each format tag to its class; :func:`load_artifact` reads a file and
:func:`artifact_from_dict` a record (a cache entry, a sweep task's result), refusing one
of another kind, or a damaged one, with its path and what it is.
"""

from __future__ import annotations

from pathlib import Path

from pycontrol.control.ilc import HeldCommandTable
from pycontrol.learning.artifact import Artifact, dispatch, read_json
from pycontrol.learning.identify import IdentifiedModel
from pycontrol.learning.network import GaussianNetwork
from pycontrol.learning.residual import GatedResidualNetwork

#: Format tag -> artifact class.
KINDS: dict[str, type[Artifact]] = {cls.FORMAT: cls for cls in (GaussianNetwork, GatedResidualNetwork,
                                                                HeldCommandTable, IdentifiedModel)}


def artifact_from_dict(data, *, where: str, expect=None) -> Artifact:
    """The artifact a JSON record describes (``expect``: a class, or a tuple, it must be)."""
    return dispatch(data, KINDS, where=where, expect=expect)


def load_artifact(path: str | Path, *, expect=None) -> Artifact:
    """Read an artifact file written by :meth:`Artifact.save` (``expect`` as above)."""
    return artifact_from_dict(read_json(path), where=str(path), expect=expect)
