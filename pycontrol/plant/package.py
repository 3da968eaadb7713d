"""A Modelica package as the source of a plant: where it is, its top model, its digest,
and the FMU contract its top model must keep.

A package is a folder holding ``package.mo`` (the Modelica convention: the folder's name
is the package's). The shipped one is ``pycontrol/data/modelica/ContourArm``; a user's
copy (``my_arm/ContourArm``, with a tool payload or another friction law) is another
:class:`ModelicaPackage`, and the plant FMU, the reference simulation and the
controllers' model all follow it. The top model is ``<package>.ServoArm`` unless named
otherwise (``pycontrol build-fmu --model``).

The contract (:data:`CONTRACT_INPUTS`, :data:`CONTRACT_OUTPUTS`,
:data:`CONTRACT_PARAMETERS`) is what the toolkit reads at the FMU boundary; a package may
add parameters and equations freely.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from pycontrol.errors import ModelError
from pycontrol.resources import modelica_dir

#: The top model's name inside a package, unless told otherwise.
TOP_MODEL_NAME = "ServoArm"
#: The inputs the drivers set, with their units.
CONTRACT_INPUTS = {"u1": "rad", "u2": "rad"}
#: The outputs the drivers read, with their units.
CONTRACT_OUTPUTS = {"q1": "rad", "q2": "rad", "qd1": "rad/s", "qd2": "rad/s", "qdd1": "rad/s2", "qdd2": "rad/s2",
                    "tau1": "N.m", "tau2": "N.m", "x": "m", "y": "m"}
#: The parameters the runner sets or reads: the torque limits and the initial state.
CONTRACT_PARAMETERS = {"tau_max1": "N.m", "tau_max2": "N.m", "q1_0": "rad", "q2_0": "rad",
                       "qd1_0": "rad/s", "qd2_0": "rad/s"}


@dataclass(frozen=True)
class ModelicaPackage:
    """A Modelica package folder and the top model in it.

    Attributes
    ----------
    folder : Path
        The package folder (it holds ``package.mo``); its name is the package's.
    model : str
        The top model's name inside the package (default ``ServoArm``), dotted for a
        nested class (``Tests.ServoArmStep``).
    """

    folder: Path
    model: str = TOP_MODEL_NAME

    @classmethod
    def shipped(cls) -> "ModelicaPackage":
        """The package shipped with the toolkit, ``ContourArm``."""
        return cls(modelica_dir() / "ContourArm")

    @classmethod
    def at(cls, folder: "str | os.PathLike[str] | None", model: str | None = None, *, where: str = "modelica") -> "ModelicaPackage":
        """The package in ``folder`` (None: the shipped one), checked to be one.

        Parameters
        ----------
        folder : str or Path or None
            The package folder, holding ``package.mo``.
        model : str or None
            The top model inside it (None: ``ServoArm``); a name starting with the
            package's own (``ContourArm.ServoArm``) is taken as fully qualified.
        where : str
            What the messages name as the source of ``folder`` (a scenario key, an option).

        Raises
        ------
        ModelError
            The folder does not exist or holds no ``package.mo``.
        """
        package = cls.shipped() if folder is None else cls(Path(folder).resolve())
        if model:
            prefix = package.name + "."
            package = cls(package.folder, model[len(prefix):] if model.startswith(prefix) else model)
        if not package.folder.is_dir():
            raise ModelError(f"{where} = {str(folder)!r}: no such folder ({package.folder})")
        if not (package.folder / "package.mo").is_file():
            raise ModelError(f"{where} = {str(folder)!r}: not a Modelica package: {package.folder} has no package.mo "
                             "(give the package's folder, e.g. my_arm/ContourArm)")
        return package

    @property
    def name(self) -> str:
        """The package's name (its folder's)."""
        return self.folder.name

    @property
    def class_name(self) -> str:
        """The top model's fully qualified name, e.g. ``ContourArm.ServoArm``."""
        return f"{self.name}.{self.model}"

    @property
    def is_shipped(self) -> bool:
        """Whether this is the shipped package's folder and top model."""
        return self == ModelicaPackage.shipped()

    def files(self) -> list[Path]:
        """The package's Modelica files (``*.mo`` and ``package.order``), sorted."""
        return sorted(p for p in self.folder.rglob("*")
                      if p.is_file() and (p.suffix == ".mo" or p.name == "package.order"))

    @property
    def digest(self) -> str:
        """SHA-256 (hex) of the package's content: the top model's name and each file's
        path inside the package and bytes. A byte-identical copy elsewhere has the same."""
        h = hashlib.sha256(self.class_name.encode() + b"\0")
        for path in self.files():
            h.update(path.relative_to(self.folder).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
        return h.hexdigest()

    @property
    def top_file(self) -> Path:
        """The file that should declare the top model (``ServoArm.mo``; else ``package.mo``)."""
        candidate = self.folder.joinpath(*self.model.split(".")).with_suffix(".mo")
        return candidate if candidate.is_file() else self.folder / "package.mo"

    def label(self) -> str:
        """How the console names it: ``ContourArm (shipped)`` or the folder and model."""
        if self.is_shipped:
            return f"{self.name} (shipped)"
        return str(self.folder) + ("" if self.model == TOP_MODEL_NAME else f" ({self.model})")

    def record(self) -> dict:
        """What a run's records say of it: name, model, folder, digest, shipped or not."""
        return {"package": self.name, "model": self.class_name, "folder": str(self.folder),
                "sha256": self.digest, "shipped": self.is_shipped}

    def explicit_model(self):
        """The top model as an explicit ODE (:func:`pycontrol.plant.modelica.load_model`),
        checked against the FMU contract (:func:`check_contract`)."""
        from pycontrol.plant.modelica import load_model

        model = load_model(str(self.folder), self.class_name)
        check_contract(model, self)
        return model


def _line_of(path: Path, name: str) -> str:
    """``, line N`` of the first declaration of ``name`` in ``path``, or ``""``."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError:
        return ""
    pattern = re.compile(rf"\b{re.escape(name)}\b")
    for number, line in enumerate(lines, start=1):
        if pattern.search(line.split("//", 1)[0]) and not line.lstrip().startswith(("equation", "annotation")):
            return f", line {number}"
    return ""


def check_contract(model, package: ModelicaPackage) -> None:
    """Raise :class:`ModelError` naming every breach of the FMU contract by ``model`` (an
    :class:`pycontrol.plant.modelica.ExplicitModel` of ``package``): a missing input,
    output or parameter of the contract, or one with another unit. Extra variables are
    allowed."""
    where = package.top_file
    declared = {"input": {v.name: v for v in model.inputs}, "output": {v.name: v for v in model.outputs},
                "parameter": {v.name: v for v in model.parameters}}
    problems = []
    for kind, wanted in (("input", CONTRACT_INPUTS), ("output", CONTRACT_OUTPUTS),
                         ("parameter", CONTRACT_PARAMETERS)):
        for name, unit in wanted.items():
            var = declared[kind].get(name)
            if var is None:
                from pycontrol.errors import did_you_mean

                problems.append(f"{where}: {package.class_name} has no {kind} {name!r} [{unit}]"
                                + did_you_mean(name, declared[kind]) + "; the FMU contract needs it")
            elif var.unit != unit:
                problems.append(f"{where}{_line_of(where, name)}: {kind} {name!r} has unit {var.unit or '(none)'!r}; "
                                f"the FMU contract needs {unit!r}")
    if problems:
        raise ModelError("\n".join(problems))
