"""modelDescription.xml (FMI 2.0 and 3.0) and buildDescription.xml of the project's FMUs,
from one description of what an FMU is (:class:`Description`), with ``xml.etree``.

The plant (:mod:`pycontrol.plant.fmu.build`) and the controller
(:mod:`pycontrol.export.controller_fmu`) each say their variables, structure and
capabilities once; :func:`model_description` writes them in either version's schema.
What differs is FMI's, not the model's:

* FMI 3.0: variables are typed elements (``<Float64 .../>``) referred to by value
  reference; ``ModelStructure`` lists ``Output``, ``ContinuousStateDerivative`` and
  ``InitialUnknown`` elements; the instantiation token is ``instantiationToken``; adjoint
  derivatives exist; source files are in ``sources/buildDescription.xml``
  (:func:`build_description`).
* FMI 2.0: variables are ``ScalarVariable`` elements with a typed child
  (``<Real declaredType=... start=.../>``) and are referred to by their 1-based position
  (``index``) in ``ModelVariables``; ``derivative`` names the state's index; ``guid``
  carries the token; source files are listed in the interface elements. The independent
  variable is left out: FMI 2.0 (section 2.2.7) declares it implicitly present, as
  ``time`` [s], when no variable is ``independent``, and an explicit one must have no
  ``start``, which FMI Library before 3.0a4 (libcosim, PyFMI, OMSimulator) reports as an
  error ("Start attribute is required for this causality, variability and initial
  combination": modelon-community/fmi-library issue 21), and a start value makes fmpy's
  validator refuse the FMU. Its value reference still answers ``fmi2GetReal`` with the time.

Every variable's ``start`` is checked against its causality, variability and initial
(FMI 2.0 section 2.2.7, FMI 3.0 section 2.4.7.5): required for inputs, parameters,
constants and ``initial`` ``exact``/``approx``; not allowed for the independent variable
and ``calculated`` ones. A description that breaks the rule is refused (ModelError).

This module imports nothing else of the project's FMU code, so that both builders can
import it.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

from pycontrol.errors import ModelError

#: Every unit the models use: the FMI type declared for it and its SI base-unit exponents.
#: Variables refer to these types (declaredType) rather than carrying a unit attribute,
#: as Modelica tools do; some importers (fmi-sim) accept units only that way.
UNIT_TYPES = {
    "s": ("Time", {"s": 1}),
    "1/s": ("LoopGain", {"s": -1}),
    "rad": ("Angle", {"rad": 1}),
    "rad/s": ("AngularVelocity", {"rad": 1, "s": -1}),
    "rad/s2": ("AngularAcceleration", {"rad": 1, "s": -2}),
    "m": ("Length", {"m": 1}),
    "kg": ("Mass", {"kg": 1}),
    "kg.m2": ("MomentOfInertia", {"kg": 1, "m": 2}),
    "N.m": ("Torque", {"kg": 1, "m": 2, "s": -2}),
    "N.m.s/rad": ("RotationalDampingConstant", {"kg": 1, "m": 2, "s": -1, "rad": -1}),
    "N.m.s2/rad": ("TorqueConstant", {"kg": 1, "m": 2, "rad": -1}),
}


def unit_type(unit: str | None) -> str | None:
    """The declared type of ``unit`` (None for no unit, None or empty); ModelError for a unit without one."""
    if not unit:
        return None
    if unit not in UNIT_TYPES:
        raise ModelError(f"unit {unit!r} has no base-unit definition in pycontrol.plant.fmu.description.UNIT_TYPES")
    return UNIT_TYPES[unit][0]


def number(v: float) -> str:
    """A real number as the descriptions write it (shortest repr: it reads back exactly)."""
    return repr(float(v))


@dataclass(frozen=True)
class Variable:
    """A Real (FMI 2.0) / Float64 (FMI 3.0) variable.

    ``unit`` selects the declared type (:data:`UNIT_TYPES`); ``derivative_of`` names the
    state whose derivative this is; ``start`` and ``min`` are left out when None."""

    name: str
    value_reference: int
    causality: str
    variability: str
    description: str
    unit: str | None = None
    initial: str | None = None
    start: float | None = None
    min: float | None = None
    derivative_of: str | None = None


@dataclass(frozen=True)
class Unknown:
    """An output, derivative or initial unknown of the model structure: the variable's name
    and those it depends on (None: the attribute is left out, it may depend on all knowns;
    empty: on none)."""

    name: str
    dependencies: tuple[str, ...] | None = None


@dataclass(frozen=True, kw_only=True)
class Description:
    """What an FMU is, independent of the FMI version it is written in.

    Attributes
    ----------
    model_identifier, model_name, description, token, tool : the identification
        (``token`` is FMI 3.0's instantiationToken and FMI 2.0's guid).
    model_exchange : the FMU offers Model Exchange beside Co-Simulation.
    directional_derivatives, adjoint_derivatives : it provides them (adjoint: FMI 3.0 only).
    error_category : the description of the ``logStatusError`` log category.
    experiment : the DefaultExperiment's attributes (startTime, stopTime, tolerance,
        stepSize; None values left out).
    variables : in value-reference order (FMI 2.0's indices follow this order).
    outputs, derivatives, initial_unknowns : the model structure.
    """

    model_identifier: str
    model_name: str
    description: str
    token: str
    tool: str
    model_exchange: bool = False
    directional_derivatives: bool = False
    adjoint_derivatives: bool = False
    error_category: str = "Refused calls and failures: the message names the variable"
    experiment: dict = field(default_factory=dict)
    variables: tuple[Variable, ...]
    outputs: tuple[Unknown, ...]
    derivatives: tuple[Unknown, ...] = ()
    initial_unknowns: tuple[Unknown, ...] = ()
    #: the Modelica source it was built from (``package``, ``model``, ``sha256``), written
    #: as the tool annotation :data:`ANNOTATION_TOOL` (FMI 3.0: an ``Annotation`` whose
    #: text is the JSON of it; FMI 2.0: a ``ModelicaSource`` element in ``VendorAnnotations``);
    #: None writes none
    source: dict | None = None

    @property
    def units(self) -> list[str]:
        """The units the variables use, and ``s`` (the time's), sorted."""
        return sorted({v.unit for v in self.variables if v.unit} | {"s"})


def check_start(v: Variable) -> None:
    """Refuse (ModelError) a variable whose ``start`` is missing where its causality,
    variability and initial require one, or present where they forbid it (FMI 2.0 section
    2.2.7; the same rule in FMI 3.0)."""
    required = v.causality in ("input", "parameter") or v.variability == "constant" or v.initial in ("exact", "approx")
    forbidden = v.causality == "independent" or v.initial == "calculated"
    if required and forbidden:
        raise ModelError(f"variable {v.name}: causality {v.causality!r} with initial {v.initial!r} is not allowed")
    if required and v.start is None:
        raise ModelError(f"variable {v.name} ({v.causality}, {v.variability}, initial {v.initial}) needs a start value")
    if forbidden and v.start is not None:
        raise ModelError(f"variable {v.name} ({v.causality}, initial {v.initial}) must not have a start value")


def _element(parent: ET.Element | None, tag: str, **attributes) -> ET.Element:
    """A new element under ``parent`` (or a root); attributes with value None are left out,
    booleans written ``true``/``false``, others with ``str``."""
    attrib = {k: ("true" if v else "false") if isinstance(v, bool) else str(v)
              for k, v in attributes.items() if v is not None}
    return ET.Element(tag, attrib) if parent is None else ET.SubElement(parent, tag, attrib)


def _text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True).decode() + "\n"


def _units(root: ET.Element, d: Description, fmi_version: int) -> None:
    units = d.units
    for unit in units:
        unit_type(unit)
    definitions = _element(root, "UnitDefinitions")
    for unit in units:
        _element(_element(definitions, "Unit", name=unit), "BaseUnit", **UNIT_TYPES[unit][1])
    types = _element(root, "TypeDefinitions")
    for unit in units:
        name = UNIT_TYPES[unit][0]
        if fmi_version == 3:
            _element(types, "Float64Type", name=name, quantity=name, unit=unit)
        else:
            _element(_element(types, "SimpleType", name=name), "Real", quantity=name, unit=unit)


def _log_categories(root: ET.Element, d: Description) -> None:
    categories = _element(root, "LogCategories")
    _element(categories, "Category", name="logStatusError", description=d.error_category)
    _element(categories, "Category", name="logStatusWarning", description="Warnings")


#: The tool name of the annotation that records an FMU's Modelica source.
ANNOTATION_TOOL = "org.pycontrol.source"


def _source(root: ET.Element, d: Description, fmi_version: int) -> None:
    """The annotation naming ``d.source`` (nothing when it is None)."""
    if d.source is None:
        return
    if fmi_version == 3:  # its text: importers read Annotation as text (fmi-sim refuses elements in it)
        holder = _element(_element(root, "Annotations"), "Annotation", type=ANNOTATION_TOOL)
        holder.text = json.dumps(d.source, sort_keys=True)
    else:
        holder = _element(_element(root, "VendorAnnotations"), "Tool", name=ANNOTATION_TOOL)
        _element(holder, "ModelicaSource", **d.source)


def recorded_source(xml_text: str | bytes) -> dict | None:
    """The Modelica source a modelDescription records (``package``, ``model``,
    ``sha256``), or None when it records none (an FMU built elsewhere)."""
    root = ET.fromstring(xml_text)
    found = root.find(f"Annotations/Annotation[@type='{ANNOTATION_TOOL}']")
    if found is not None:
        try:
            record = json.loads(found.text or "")
        except json.JSONDecodeError:
            return None
        return {str(k): str(v) for k, v in record.items()} if isinstance(record, dict) else None
    found = root.find(f"VendorAnnotations/Tool[@name='{ANNOTATION_TOOL}']/ModelicaSource")
    return dict(found.attrib) if found is not None else None


def _dependencies(refs: list[int] | None) -> dict:
    if refs is None:
        return {}
    return {"dependencies": " ".join(map(str, refs)),
            "dependenciesKind": " ".join(["dependent"] * len(refs)) if refs else None}


def model_description(d: Description, fmi_version: int, sources: list[str] = ()) -> str:
    """modelDescription.xml of ``d`` in FMI ``fmi_version`` (2 or 3); ``sources``: the C
    files FMI 2.0 lists in its interface elements (FMI 3.0: :func:`build_description`)."""
    for v in d.variables:
        check_start(v)
    if fmi_version == 3:
        return _fmi3(d)
    if fmi_version == 2:
        return _fmi2(d, sources)
    raise ModelError(f"fmi_version must be 2 or 3, not {fmi_version!r}")


def _fmi3(d: Description) -> str:
    vr = {v.name: v.value_reference for v in d.variables}
    root = _element(None, "fmiModelDescription", fmiVersion="3.0", modelName=d.model_name, description=d.description,
                    instantiationToken=d.token, generationTool=d.tool, variableNamingConvention="structured")
    caps = {"canGetAndSetFMUState": True, "canSerializeFMUState": True,
            "providesDirectionalDerivatives": True if d.directional_derivatives else None,
            "providesAdjointDerivatives": True if d.adjoint_derivatives else None}
    if d.model_exchange:
        _element(root, "ModelExchange", modelIdentifier=d.model_identifier, **caps, needsCompletedIntegratorStep=False)
    _element(root, "CoSimulation", modelIdentifier=d.model_identifier, **caps,
             canHandleVariableCommunicationStepSize=True, canReturnEarlyAfterIntermediateUpdate=False,
             hasEventMode=False, maxOutputDerivativeOrder=0)
    _units(root, d, 3)
    _log_categories(root, d)
    _element(root, "DefaultExperiment", **d.experiment)
    variables = _element(root, "ModelVariables")
    for v in d.variables:
        _element(variables, "Float64", name=v.name, valueReference=v.value_reference, causality=v.causality,
                 variability=v.variability, initial=v.initial, description=v.description,
                 declaredType=unit_type(v.unit), min=None if v.min is None else number(v.min),
                 start=None if v.start is None else number(v.start),
                 derivative=None if v.derivative_of is None else vr[v.derivative_of])
    structure = _element(root, "ModelStructure")
    for tag, unknowns in (("Output", d.outputs), ("ContinuousStateDerivative", d.derivatives),
                          ("InitialUnknown", d.initial_unknowns)):
        for u in unknowns:
            refs = None if u.dependencies is None else [vr[n] for n in u.dependencies]
            _element(structure, tag, valueReference=vr[u.name], **_dependencies(refs))
    _source(root, d, 3)  # FMI 3.0: Annotations come last
    return _text(root)


def _fmi2(d: Description, sources: list[str]) -> str:
    # the independent variable is implicit in FMI 2.0 (module docstring)
    written = [v for v in d.variables if v.causality != "independent"]
    index = {v.name: i for i, v in enumerate(written, start=1)}
    root = _element(None, "fmiModelDescription", fmiVersion="2.0", modelName=d.model_name, guid=d.token,
                    description=d.description, generationTool=d.tool, variableNamingConvention="structured",
                    numberOfEventIndicators=0)
    caps = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True,
            "providesDirectionalDerivative": True if d.directional_derivatives else None,
            "canNotUseMemoryManagementFunctions": True}
    interfaces = []
    if d.model_exchange:
        interfaces.append(_element(root, "ModelExchange", modelIdentifier=d.model_identifier,
                                   completedIntegratorStepNotNeeded=True, **caps))
    interfaces.append(_element(root, "CoSimulation", modelIdentifier=d.model_identifier,
                               canHandleVariableCommunicationStepSize=True, canInterpolateInputs=False,
                               maxOutputDerivativeOrder=0, **caps))
    for interface in interfaces:
        files = _element(interface, "SourceFiles")
        for s in sources:
            _element(files, "File", name=s)
    _units(root, d, 2)
    _log_categories(root, d)
    _element(root, "DefaultExperiment", **d.experiment)
    _source(root, d, 2)
    variables = _element(root, "ModelVariables")
    for v in written:
        variables.append(ET.Comment(f" index {index[v.name]} "))
        scalar = _element(variables, "ScalarVariable", name=v.name, valueReference=v.value_reference,
                          causality=v.causality, variability=v.variability, initial=v.initial,
                          description=v.description)
        _element(scalar, "Real", declaredType=unit_type(v.unit), min=None if v.min is None else number(v.min),
                 start=None if v.start is None else number(v.start),
                 derivative=None if v.derivative_of is None else index[v.derivative_of])
    structure = _element(root, "ModelStructure")
    for tag, unknowns in (("Outputs", d.outputs), ("Derivatives", d.derivatives),
                          ("InitialUnknowns", d.initial_unknowns)):
        if not unknowns:
            continue
        group = _element(structure, tag)
        for u in sorted(unknowns, key=lambda u: index[u.name]):  # FMI 2.0: in index order
            refs = None if u.dependencies is None else sorted(index[n] for n in u.dependencies)
            _element(group, "Unknown", index=index[u.name], **_dependencies(refs))
    return _text(root)


def build_description(sources: list[str], model_identifier: str) -> str:
    """sources/buildDescription.xml (FMI 3.0) naming the C ``sources`` to compile, and the
    one library to link, the C math library (external: libm on Linux, which a loader
    without it already loaded does not supply; part of the C runtime on Windows and macOS)."""
    root = _element(None, "fmiBuildDescription", fmiVersion="3.0")
    configuration = _element(root, "BuildConfiguration", modelIdentifier=model_identifier)
    files = _element(configuration, "SourceFileSet", language="C99")
    for s in sources:
        _element(files, "SourceFile", name=s)
    _element(configuration, "Library", name="m", external="true",
             description="the C math library (-lm on Linux; in the C runtime on Windows and macOS)")
    return _text(root)
