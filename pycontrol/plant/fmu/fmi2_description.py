"""modelDescription.xml of the FMI 2.0 plant FMU: the same variables, value references,
units, descriptions, start values and bounds as the FMI 3.0 one (:func:`pycontrol.plant.fmu.build.model_description`),
in FMI 2.0's schema.

Differences that are FMI 2.0's, not the model's: variables are ``ScalarVariable``
elements with a typed child (``<Real declaredType=... start=.../>``) and are referred to
by their 1-based position (``index``) in ``ModelVariables``, not by value reference;
``derivative`` names the state's index; ``guid`` carries the instantiation token;
adjoint derivatives do not exist; source files are listed in the interface elements.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from pycontrol.errors import ModelError
from pycontrol.plant.fmu.build import (FIXED_PARAMETERS, MODEL_IDENTIFIER, UNIT_TYPES, _attr, _fmt,
                                 _jacobian_pattern, _type, value_references)
from pycontrol.plant.modelica import ExplicitModel


def model_description_fmi2(model: ExplicitModel, token: str, tool: str, sources: list[str]) -> str:
    """modelDescription.xml (FMI 2.0) of the FMU whose C sources are ``sources``."""
    vr = value_references(model)
    index = {name: ref + 1 for name, ref in vr.items()}  # ScalarVariables are written in value-reference order
    units = sorted({v.unit for v in (*model.parameters, *model.inputs, *model.outputs, *model.states) if v.unit}
                   | {"s"})
    unknown = [u for u in units if u not in UNIT_TYPES]
    if unknown:
        raise ModelError(f"units without a base-unit definition in pycontrol.plant.fmu.build: {unknown}")
    files = "".join(f'<File name="{s}"/>' for s in sources)
    caps = ('canGetAndSetFMUstate="true" canSerializeFMUstate="true" providesDirectionalDerivative="true" '
            f'canNotUseMemoryManagementFunctions="true"><SourceFiles>{files}</SourceFiles>')
    exp = model.experiment
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           f'<fmiModelDescription fmiVersion="2.0" {_attr(modelName=model.name, guid=token, description=model.description, generationTool=tool, variableNamingConvention="structured", numberOfEventIndicators=0)}>',
           f'  <ModelExchange modelIdentifier="{MODEL_IDENTIFIER}" completedIntegratorStepNotNeeded="true" '
           f'{caps}</ModelExchange>',
           f'  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true" '
           f'canInterpolateInputs="false" maxOutputDerivativeOrder="0" {caps}</CoSimulation>',
           "  <UnitDefinitions>"]
    for unit in units:
        base = " ".join(f'{k}="{e}"' for k, e in UNIT_TYPES[unit][1].items())
        out.append(f'    <Unit name={quoteattr(unit)}><BaseUnit {base}/></Unit>')
    out += ["  </UnitDefinitions>", "  <TypeDefinitions>"]
    for unit in units:
        name = UNIT_TYPES[unit][0]
        out.append(f'    <SimpleType name="{name}"><Real quantity="{name}" unit={quoteattr(unit)}/></SimpleType>')
    out += ["  </TypeDefinitions>",
            "  <LogCategories>",
            '    <Category name="logStatusError" description="Refused calls and failures: the message names the variable or parameter"/>',
            '    <Category name="logStatusWarning" description="Warnings"/>',
            "  </LogCategories>",
            f'  <DefaultExperiment startTime="{_fmt(exp.start_time)}" stopTime="{_fmt(exp.stop_time)}" '
            f'tolerance="{_fmt(exp.tolerance)}" stepSize="{_fmt(exp.interval)}"/>',
            "  <ModelVariables>"]

    def scalar(comment_index: int, real: str, **attributes) -> None:
        out.append(f'    <!-- {comment_index} --><ScalarVariable {_attr(**attributes)}><Real {real}/></ScalarVariable>')

    scalar(1, _attr(declaredType="Time"), name="time", valueReference=0, causality="independent",
           variability="continuous", description="Simulation time")
    for v in model.parameters:
        variability = "fixed" if v.name in FIXED_PARAMETERS else "tunable"
        mn = _fmt(v.min) if v.min > float("-inf") else None
        scalar(index[v.name], _attr(declaredType=_type(v.unit), min=mn, start=_fmt(v.start)), name=v.name,
               valueReference=vr[v.name], causality="parameter", variability=variability, description=v.description)
    # continuous, held by the importer between communication points: see the FMI 3.0 description
    for v in model.inputs:
        scalar(index[v.name], _attr(declaredType=_type(v.unit), start=_fmt(v.start)), name=v.name,
               valueReference=vr[v.name], causality="input", variability="continuous", description=v.description)
    for v in model.outputs:
        scalar(index[v.name], _attr(declaredType=_type(v.unit)), name=v.name, valueReference=vr[v.name],
               causality="output", variability="continuous", initial="calculated", description=v.description)
    for v in model.states:
        scalar(index[v.name], _attr(declaredType=_type(v.unit)), name=v.name, valueReference=vr[v.name],
               causality="local", variability="continuous", initial="calculated", description=v.description)
    for v, d in zip(model.states, model.derivatives):
        dunit = {"rad": "rad/s", "rad/s": "rad/s2"}.get(v.unit)
        scalar(index[d], _attr(declaredType=_type(dunit), derivative=index[v.name]), name=d, valueReference=vr[d],
               causality="local", variability="continuous", initial="calculated",
               description="Time derivative of " + v.name)
    out.append("  </ModelVariables>")
    pattern = _jacobian_pattern(model)
    knowns = [index[v.name] for v in model.states] + [index[v.name] for v in model.inputs]

    def unknown_element(name: str, row: int) -> str:
        refs = [str(k) for k, on in zip(knowns, pattern[row]) if on]
        return (f'      <Unknown index="{index[name]}" dependencies="{" ".join(refs)}" '
                f'dependenciesKind="{" ".join(["dependent"] * len(refs))}"/>')

    nx = len(model.states)
    out += ["  <ModelStructure>", "    <Outputs>"]
    out += [unknown_element(v.name, nx + i) for i, v in enumerate(model.outputs)]
    out += ["    </Outputs>", "    <Derivatives>"]
    out += [unknown_element(d, i) for i, d in enumerate(model.derivatives)]
    out += ["    </Derivatives>", "    <InitialUnknowns>"]
    initial = [v.name for v in model.outputs] + [v.name for v in model.states] + list(model.derivatives)
    out += [f'      <Unknown index="{index[name]}"/>' for name in sorted(initial, key=index.get)]
    out += ["    </InitialUnknowns>", "  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(out)
