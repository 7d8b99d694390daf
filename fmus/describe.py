#!/usr/bin/env python3
"""Writes an FMU's modelDescription.xml and the C table of its variables (vars.h) from one model
file (fmus/models/<model>.json), so the description and the code cannot disagree on a name, a
value reference or a start value.

    python3 describe.py MODEL.json --fmi 2|3 --interface cs|me --out DIR

Value reference 0 is `time` (the independent variable); the model's variables follow from 1 in
the order of the file. Every variable is a Real (FMI 2.0) / Float64 (FMI 3.0). The GUID (FMI
2.0) or instantiation token (FMI 3.0) is a name-based UUID of the model file's content, the FMI
version and the interface, so it changes whenever the variables do.
"""

import argparse
import json
import re
import uuid
from pathlib import Path
from xml.sax.saxutils import quoteattr

TOOL = "Encircle fmus/describe.py"
CAUSALITIES = {"parameter", "input", "output", "local"}


def load(path):
    text = Path(path).read_text()
    model = json.loads(text)
    names = [v["name"] for v in model["variables"]]
    if len(set(names)) != len(names):
        raise SystemExit(f"{path}: a variable name appears twice")
    for v in model["variables"]:
        if v["causality"] not in CAUSALITIES:
            raise SystemExit(f"{path}: {v['name']}: causality {v['causality']!r}")
        if v["causality"] in ("parameter", "input") and "start" not in v:
            raise SystemExit(f"{path}: {v['name']}: a {v['causality']} needs a start value")
    for state, der in model.get("states", []):
        if state not in names or der not in names:
            raise SystemExit(f"{path}: state {state} / {der} is not a variable")
    return model, text


def variables(model):
    """(value reference, variable) in order, time first."""
    time = {"name": "time", "causality": "independent", "description": "simulation time, s"}
    return list(enumerate([time] + model["variables"]))


def token(text, fmi, interface):
    return "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL, f"encircle-fmu:{fmi}:{interface}:{text}")


def start_of(v):
    # repr() is the shortest decimal that reads back as the same double (C's strtod too).
    return repr(float(v["start"]))


def attrs(**kw):
    return " ".join(f"{k}={quoteattr(str(v))}" for k, v in kw.items() if v is not None)


def derivative_of(model, name):
    """The state whose derivative `name` is, if it is one."""
    return next((s for s, d in model.get("states", []) if d == name), None)


def fmi2_variable(model, vr, v, index):
    c = v["causality"]
    kw = {"name": v["name"], "valueReference": vr, "description": v.get("description")}
    if c == "independent":
        kw.update(causality="independent", variability="continuous")
        return f"    <ScalarVariable {attrs(**kw)}><Real/></ScalarVariable>"
    real = {}
    if c == "parameter":
        kw.update(causality="parameter", variability="fixed", initial="exact")
        real["start"] = start_of(v)
    elif c == "input":
        kw.update(causality="input", variability="continuous")
        real["start"] = start_of(v)
    else:
        kw.update(causality=c, variability="continuous", initial="calculated")
    state = derivative_of(model, v["name"])
    if state is not None:
        real["derivative"] = index[state]
    return f"    <ScalarVariable {attrs(**kw)}><Real {attrs(**real)}/></ScalarVariable>"


def unknowns(model, vs, index):
    outputs = [v for _, v in vs if v["causality"] == "output"]
    ders = [d for _, d in model.get("states", [])]
    states = [s for s, _ in model.get("states", [])]
    initial = {v["name"] for v in outputs} | set(ders) | set(states)
    initial = [v["name"] for _, v in vs if v["name"] in initial]
    return [v["name"] for v in outputs], ders, initial


def fmi2(model, text, interface):
    vs = variables(model)
    index = {v["name"]: i + 1 for i, (_, v) in enumerate(vs)}
    ident = model["identifier"]
    exp = model["default_experiment"]
    kind = {"modelIdentifier": ident, "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
            "providesDirectionalDerivative": "false", "canNotUseMemoryManagementFunctions": "false",
            "canBeInstantiatedOnlyOncePerProcess": "false"}
    if interface == "cs":
        kind.update(canHandleVariableCommunicationStepSize="true", canInterpolateInputs="false",
                    maxOutputDerivativeOrder="0", canRunAsynchronuously="false")
        element = f"  <CoSimulation {attrs(**kind)}/>"
    else:
        kind.update(completedIntegratorStepNotNeeded="true")
        element = f"  <ModelExchange {attrs(**kind)}/>"
    head = attrs(fmiVersion="2.0", modelName=ident, guid=token(text, 2, interface),
                 description=model["description"], generationTool=TOOL,
                 variableNamingConvention="flat",
                 numberOfEventIndicators=model.get("event_indicators", 0))
    outs, ders, initial = unknowns(model, vs, index)
    listed = lambda names: "".join(f'<Unknown index="{index[n]}"/>' for n in names)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<fmiModelDescription {head}>", element,
             f'  <DefaultExperiment startTime="0.0" stopTime="{exp["stop"]!r}" stepSize="{exp["step"]!r}"/>',
             "  <ModelVariables>"]
    lines += [fmi2_variable(model, vr, v, index) for vr, v in vs]
    lines += ["  </ModelVariables>", "  <ModelStructure>",
              f"    <Outputs>{listed(outs)}</Outputs>"]
    if ders:
        lines.append(f"    <Derivatives>{listed(ders)}</Derivatives>")
    lines += [f"    <InitialUnknowns>{listed(initial)}</InitialUnknowns>", "  </ModelStructure>",
              "</fmiModelDescription>", ""]
    return "\n".join(lines)


def fmi3_variable(model, vr, v, vrs):
    c = v["causality"]
    kw = {"name": v["name"], "valueReference": vr, "description": v.get("description")}
    if c == "independent":
        kw.update(causality="independent", variability="continuous")
    elif c == "parameter":
        kw.update(causality="parameter", variability="fixed", start=start_of(v))
    elif c == "input":
        kw.update(causality="input", variability="continuous", start=start_of(v))
    else:
        kw.update(causality=c, variability="continuous", initial="calculated")
    state = derivative_of(model, v["name"])
    if state is not None:
        kw["derivative"] = vrs[state]
    return f"    <Float64 {attrs(**kw)}/>"


def fmi3(model, text, interface):
    if interface != "cs":
        raise SystemExit("FMI 3.0: only co-simulation descriptions are written")
    vs = variables(model)
    vrs = {v["name"]: vr for vr, v in vs}
    ident = model["identifier"]
    exp = model["default_experiment"]
    kind = attrs(modelIdentifier=ident, canHandleVariableCommunicationStepSize="true",
                 canGetAndSetFMUState="true", canSerializeFMUState="true",
                 providesDirectionalDerivatives="false", providesAdjointDerivatives="false",
                 canBeInstantiatedOnlyOncePerProcess="false", hasEventMode="false",
                 providesIntermediateUpdate="false", canReturnEarlyAfterIntermediateUpdate="false")
    head = attrs(fmiVersion="3.0", modelName=ident, instantiationToken=token(text, 3, interface),
                 description=model["description"], generationTool=TOOL,
                 variableNamingConvention="flat")
    outs, ders, initial = unknowns(model, vs, vrs)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', f"<fmiModelDescription {head}>",
             f"  <CoSimulation {kind}/>",
             f'  <DefaultExperiment startTime="0.0" stopTime="{exp["stop"]!r}" stepSize="{exp["step"]!r}"/>',
             "  <ModelVariables>"]
    lines += [fmi3_variable(model, vr, v, vrs) for vr, v in vs]
    lines += ["  </ModelVariables>", "  <ModelStructure>"]
    lines += [f'    <Output valueReference="{vrs[n]}"/>' for n in outs]
    lines += [f'    <ContinuousStateDerivative valueReference="{vrs[n]}"/>' for n in ders]
    lines += [f'    <InitialUnknown valueReference="{vrs[n]}"/>' for n in initial]
    lines += ["  </ModelStructure>", "</fmiModelDescription>", ""]
    return "\n".join(lines)


def c_name(name):
    return re.sub(r"\W+", "_", name).strip("_")


def header(model, text, fmi, interface):
    vs = variables(model)
    kinds = {"independent": "CAUSALITY_INDEPENDENT", "parameter": "CAUSALITY_PARAMETER",
             "input": "CAUSALITY_INPUT", "output": "CAUSALITY_OUTPUT", "local": "CAUSALITY_LOCAL"}
    lines = ["/* Written by fmus/describe.py from the model file: do not edit. */",
             "#ifndef ENCIRCLE_FMU_VARS_H", "#define ENCIRCLE_FMU_VARS_H", '#include "model.h"',
             f'#define MODEL_IDENTIFIER "{model["identifier"]}"',
             f'#define INSTANTIATION_TOKEN "{token(text, fmi, interface)}"',
             f"#define N_VARIABLES {len(vs)}",
             f"#define N_STATES {len(model.get('states', []))}",
             f"#define N_EVENT_INDICATORS {model.get('event_indicators', 0)}",
             f"#define HAS_CO_SIMULATION {int(interface == 'cs')}",
             f"#define HAS_MODEL_EXCHANGE {int(interface == 'me')}"]
    lines += [f"#define VR_{c_name(v['name'])} {vr}" for vr, v in vs]
    # The tables, for the one file that defines VARIABLE_TABLES (the FMI wrapper).
    lines += ["#ifdef VARIABLE_TABLES", "static const VariableInfo VARIABLES[N_VARIABLES] = {"]
    for _, v in vs:
        start = start_of(v) if "start" in v else "0.0"
        lines.append(f'    {{"{v["name"]}", {kinds[v["causality"]]}, {start}}},')
    lines += ["};", "#endif"]
    states = model.get("states", [])
    if states:
        # The continuous states and their derivatives, in order, as initialisers.
        lines.append("#define STATE_VRS {%s}" % ", ".join(f"VR_{c_name(s)}" for s, _ in states))
        lines.append("#define DERIVATIVE_VRS {%s}" %
                     ", ".join(f"VR_{c_name(d)}" for _, d in states))
    lines += ["#endif", ""]
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("model")
    p.add_argument("--fmi", type=int, choices=(2, 3), required=True)
    p.add_argument("--interface", choices=("cs", "me"), required=True)
    p.add_argument("--out", required=True)
    a = p.parse_args()
    model, text = load(a.model)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    xml = (fmi2 if a.fmi == 2 else fmi3)(model, text, a.interface)
    (out / "modelDescription.xml").write_text(xml)
    (out / "vars.h").write_text(header(model, text, a.fmi, a.interface))


if __name__ == "__main__":
    main()
