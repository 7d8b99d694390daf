"""FMPy's side of tests/tests/fmu_fmpy.rs: FMPy (PyPI `fmpy`), a third-party FMI tool, runs our
FMUs and writes what it sees; the Rust test compares it with `encircle fmu simulate` and with the
built-in models.

    fmpy_check.py simulate FMU --step H --stop T [--set NAME=VALUE]... --out CSV
        fmpy.simulate_fmu(fmi_type='CoSimulation', step_size=H, output_interval=H, ...)
        (with --model-exchange [--tolerance R]: FMPy's CVode on the FMU's model-exchange
        interface, output every H)
    fmpy_check.py steps FMU --step H --stop T [--set NAME=VALUE]... --out CSV
        FMPy's own FMU2Slave / FMU3Slave, doStep(k H, H) for k = 0, 1, ... (every step exactly H)
    fmpy_check.py validate FMU...      fmpy.validation.validate_fmu: no problem in any
    fmpy_check.py behaviour FMU        bad input, reset, instances, FMU state (below)
    fmpy_check.py headers              the folder of the standard's headers FMPy ships

A CSV is `time,<outputs in modelDescription order>`, every value as Python's repr (the shortest
decimal that reads back as the same double).
"""

import argparse
import ctypes
import math
import os
import sys

import fmpy
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy.fmi3 import FMU3Slave, fmi3LogMessageCallback


def outputs(md):
    """The outputs FMPy records: every one but strings, binaries and clocks."""
    return [v for v in md.modelVariables
            if v.causality == "output" and v.type not in ("String", "Binary", "Clock")]


def write_csv(path, names, rows):
    with open(path, "w") as f:
        f.write(",".join(["time"] + names) + "\n")
        for row in rows:
            f.write(",".join(repr(float(x)) for x in row) + "\n")


def parse_sets(pairs):
    out = {}
    for p in pairs:
        name, _, value = p.partition("=")
        out[name] = float(value)
    return out


def simulate(a):
    md = read_model_description(a.fmu)
    names = [v.name for v in outputs(md)]
    if a.model_exchange:
        # FMPy's own solver (CVode) integrates the model and locates its events.
        kind = dict(fmi_type="ModelExchange", relative_tolerance=a.tolerance)
    else:
        kind = dict(fmi_type="CoSimulation", step_size=a.step)
    r = simulate_fmu(a.fmu, output_interval=a.step, stop_time=a.stop,
                     start_values=parse_sets(a.set), output=names, **kind)
    write_csv(a.out, names, ([row[n] for n in ["time"] + names] for row in r))


class Log:
    """The messages an instance logs, through FMPy's own callback types."""

    def __init__(self):
        self.lines = []

    def fmi2(self):
        def logger(env, name, status, category, message):
            self.lines.append((status, message.decode()))
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        self.keep = cb
        return cb

    def fmi3(self):
        def logger(env, status, category, message):
            self.lines.append((status, message.decode()))
        self.keep = logger
        return logger


class Instance:
    """One co-simulation instance through FMPy's classes, FMI 2.0 or 3.0 alike."""

    def __init__(self, path, md, unzipped, name):
        self.md, self.log = md, Log()
        self.v3 = md.fmiVersion.startswith("3")
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=unzipped, instanceName=name,
                       modelIdentifier=md.coSimulation.modelIdentifier)
        if self.v3:
            self.fmu.instantiate(logMessage=self.log.fmi3())
        else:
            self.fmu.instantiate(callbacks=self.log.fmi2())

    def init(self, sets):
        if self.v3:
            self.set(sets)
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.set(sets)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values):
        vrs = [self.vr[n] for n in values]
        (self.fmu.setFloat64 if self.v3 else self.fmu.setReal)(vrs, list(values.values()))

    def get(self, names):
        vrs = [self.vr[n] for n in names]
        return list((self.fmu.getFloat64 if self.v3 else self.fmu.getReal)(vrs))

    def step(self, t, h):
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def steps(a):
    md = read_model_description(a.fmu)
    names = [v.name for v in outputs(md)]
    fmu = Instance(a.fmu, md, extract(a.fmu), "steps")
    fmu.init(parse_sets(a.set))
    n = round(a.stop / a.step)
    rows = [[0.0] + fmu.get(names)]
    for k in range(n):
        fmu.step(k * a.step, a.step)
        rows.append([(k + 1) * a.step] + fmu.get(names))
    fmu.free()
    write_csv(a.out, names, rows)


def validate(a):
    from fmpy.validation import validate_fmu
    bad = 0
    for path in a.fmu:
        problems = validate_fmu(path)
        print(f"{os.path.basename(path)}: {len(problems)} problems {problems}")
        bad += len(problems)
    sys.exit(1 if bad else 0)


def refused(call):
    try:
        call()
    except FMICallException as e:
        return e.status
    return None


def behaviour(a):
    """Bad input is refused (fmi2Error / fmi3Error, a logged message naming the variable) and
    changes nothing; two instances do not share state; reset goes back to the start values; an
    FMU state restores a trajectory to the bit."""
    md = read_model_description(a.fmu)
    unzipped = extract(a.fmu)
    names = [v.name for v in outputs(md)]
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    params = [v.name for v in md.modelVariables if v.causality == "parameter"]
    one, two = (Instance(a.fmu, md, unzipped, n) for n in ("one", "two"))
    # A NaN for the first input (the first parameter, before initialisation, for an FMU
    # without inputs) is refused, logged by name, and changes nothing.
    bad, who = (inputs[0], one) if inputs else (params[0], two)
    if not inputs:
        kept = two.get(params)
        status = refused(lambda: two.set({bad: math.nan}))
        assert two.get(params) == kept, "a refused set changed a value"
    one.init({params[0]: 0.5})
    if inputs:
        kept = one.get(names + inputs)
        status = refused(lambda: one.set({bad: math.nan}))
        assert one.get(names + inputs) == kept, "a refused set changed a value"
    two.init({params[0]: 0.5})
    assert status == 3, f"NaN for {bad}: status {status}, not 3 (error)"
    said = [m for s, m in who.log.lines if bad in m and "not a finite number" in m]
    assert said, f"no logged message names {bad}: {who.log.lines}"
    status = refused(lambda: one.set({params[0]: 1.0}))
    assert status == 3, f"a fixed parameter set after initialisation: status {status}"
    status = refused(lambda: one.set({names[0]: 1.0}))
    assert status == 3, f"an output set: status {status}"
    status = refused(lambda: one.step(0.0, -0.01))
    assert status == 3, f"a negative step: status {status}"
    drive = {inputs[0]: 0.3} if inputs else {}
    one.set(drive)
    start = one.get(names)
    for k in range(50):
        one.step(k * 0.01, 0.01)
    assert two.get(names) == start and one.get(names) != start, \
        "the second instance moved with the first, or the first did not move"
    saved = one.fmu.getFMUState() if one.v3 else one.fmu.getFMUstate()
    for k in range(50, 100):
        one.step(k * 0.01, 0.01)
    end = one.get(names)
    (one.fmu.setFMUState if one.v3 else one.fmu.setFMUstate)(saved)
    for k in range(50, 100):
        one.step(k * 0.01, 0.01)
    assert one.get(names) == end, "an FMU state did not restore the trajectory"
    one.fmu.reset()
    one.init({params[0]: 0.5})
    one.set(drive)
    assert one.get(names) == start, "reset did not go back to the start"
    one.free()
    two.free()
    print(f"{os.path.basename(a.fmu)}: bad input refused and logged ({said[0]!r}), "
          "instances apart, FMU state and reset exact")
    for bad in a.bad_parameter:
        # A finite parameter out of its range is refused when Initialization Mode ends.
        name = bad.partition("=")[0]
        three = Instance(a.fmu, md, unzipped, "three")
        status = refused(lambda: three.init(parse_sets([bad])))
        said = [m for s, m in three.log.lines if name in m]
        assert status == 3 and said, f"{bad}: status {status}, log {three.log.lines}"
        three.fmu.freeInstance()
        print(f"{os.path.basename(a.fmu)}: {bad} refused ({said[0]!r})")


def headers(_):
    print(os.path.join(os.path.dirname(fmpy.__file__), "c-code"))


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name in ("simulate", "steps"):
        s = sub.add_parser(name)
        s.add_argument("fmu")
        s.add_argument("--step", type=float, required=True)
        s.add_argument("--stop", type=float, required=True)
        s.add_argument("--set", action="append", default=[])
        s.add_argument("--out", required=True)
    sim = sub.choices["simulate"]
    sim.add_argument("--model-exchange", action="store_true",
                     help="simulate the model-exchange interface (--step is the output interval)")
    sim.add_argument("--tolerance", type=float, help="the ME solver's relative tolerance")
    sub.add_parser("validate").add_argument("fmu", nargs="+")
    b = sub.add_parser("behaviour")
    b.add_argument("fmu")
    b.add_argument("--bad-parameter", action="append", default=[],
                   help="NAME=VALUE, a parameter out of its range that initialisation refuses")
    sub.add_parser("headers")
    a = p.parse_args()
    {"simulate": simulate, "steps": steps, "validate": validate, "behaviour": behaviour,
     "headers": headers}[a.command](a)


if __name__ == "__main__":
    main()
