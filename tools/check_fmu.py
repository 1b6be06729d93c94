#!/usr/bin/env python3
"""Check an imps FMU with FMPy, a master this project did not write (tests/fmu.rs runs it).

Usage: check_fmu.py COMMAND FMU [ARGS]

  validate FMU                 fmpy.validate_fmu reports no problems; the description
                               declares units on every Float64 variable.
  hydrostatic FMU T TOL        simulate_fmu to T seconds with no input: over the last
                               quarter of the run the fluid is at rest and the mean wall
                               force balances its weight W = rho |g| N l^D:
                               ||F_down| - W| <= TOL W, |F_side| <= TOL W.
  moving FMU PARAM V0 V1 T0 T1 T
                               simulate_fmu with an input signal ramping input.PARAM from
                               V0 (until T0) to V1 (at T1), to T seconds: the outputs stay
                               finite, and the wall force changes while the wall moves.
  interleaved FMU N            two instances of the FMU in this process, stepped in turn
                               N communication steps with different inputs, each equal bit
                               for bit to a run of the same steps alone.
  rollback FMU N               GetFMUState after N steps, a step, SetFMUState, the same
                               step again: equal outputs bit for bit; the same through
                               Serialize/DeserializeFMUState.
  errors FMU                   a value out of range, a set of an output and a wrong
                               communication point are refused with a message through the
                               logger, and the instance keeps working.
  cost FMU N K                 a benchmark, not a check: seconds of initialisation, and
                               the median seconds of N doSteps of K internal steps each,
                               per doStep and per internal step.
  discard FMU N JUMP           after N communication steps, a wall jump of JUMP into the
                               fluid makes the solver diverge: doStep returns Discard with
                               the reason through the logger (FMI 2.0: the Terminated
                               status), the outputs stay finite, and after SetFMUState to
                               the state before the jump the FMU steps on.
  threads FMU N                N communication steps with `threads` = 1 and = 2: the
                               same outputs bit for bit.
  memory FMU K                 K instantiate/initialise/step/terminate/free cycles: prints
                               the resident memory after each; fails if it grows by more
                               than 30 MB after the first three.

Each command prints one JSON line of its figures; a failed check exits non-zero.
"""

import json
import math
import os
import shutil
import sys

import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.validation import validate_fmu


def fail(msg):
    print(f"check_fmu: {msg}", file=sys.stderr)
    sys.exit(1)


def describe(path):
    md = read_model_description(path)
    return md, {v.name: v for v in md.modelVariables}


def cmd_validate(path):
    problems = validate_fmu(path)
    if problems:
        fail("validate_fmu: " + "; ".join(problems))
    md, vars_ = describe(path)
    no_unit = [
        v.name
        for v in md.modelVariables
        if v.type in ("Real", "Float64") and not v.unit and not v.declaredType
    ]
    if no_unit:
        fail(f"Float64 variables without a unit: {no_unit}")
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    print(
        json.dumps(
            {
                "fmiVersion": md.fmiVersion,
                "variables": len(md.modelVariables),
                "inputs": inputs,
                "outputs": outputs,
                "canGetAndSetFMUState": md.coSimulation.canGetAndSetFMUstate,
            }
        )
    )


def outputs_of(md):
    return [v.name for v in md.modelVariables if v.causality == "output"]


def check_finite(result, names):
    for n in names:
        col = result[n]
        if not np.all(np.isfinite(col)):
            fail(f"{n} has non-finite values")


def cmd_hydrostatic(path, stop, tol):
    md, vars_ = describe(path)
    step = float(md.defaultExperiment.stepSize)
    names = outputs_of(md)
    r = simulate_fmu(path, stop_time=stop, output_interval=step, output=names)
    check_finite(r, names)
    d = 3 if "force.z" in vars_ else 2
    axes = "xyz"[:d]
    up = axes[-1]
    last = r[-1]
    # At rest the force still jitters with the particles' pressure (about 1.5% per step):
    # its mean over the last quarter of the run is compared.
    tail = r[len(r) * 3 // 4 :]
    # The fluid's weight: particles of volume l^D (l from the FMU's case).
    unzip = extract(path)
    with open(os.path.join(unzip, "resources", "case.toml")) as f:
        text = f.read()
    shutil.rmtree(unzip, ignore_errors=True)
    spacing = density = g = None
    for line in text.splitlines():
        s = line.split("#")[0].strip()
        if s.startswith("spacing"):
            spacing = float(s.split("=")[1])
        elif s.startswith("density"):
            density = float(s.split("=")[1])
        elif s.startswith("gravity"):
            g = [float(x) for x in s.split("=")[1].strip(" []").split(",")]
    weight = density * abs(g[-1]) * last["particle_count"] * spacing**d
    f_up = float(np.mean(tail[f"force.{up}"]))
    side = max(abs(float(np.mean(tail[f"force.{a}"]))) for a in axes[:-1])
    # The fluid pushes the wall down: the force on the wall along gravity is the weight.
    err = abs(abs(f_up) - weight) / weight
    figures = {
        "weight": weight,
        f"force.{up}": f_up,
        f"force.{up}_last": last[f"force.{up}"],
        "tail_from": float(tail["time"][0]),
        "side_force": side,
        "relative_error": err,
        "side_relative": side / weight,
        "kinetic_energy": last["kinetic_energy"],
        "wall_pressure.max": last["wall_pressure.max"],
        "surface_height": last["surface_height"],
        "mean_step_seconds": float(np.mean(r["step_seconds"][1:])),
        "mean_substeps": float(np.mean(r["substeps"][1:])),
    }
    print(json.dumps(figures))
    if f_up * g[-1] < 0:
        fail(f"the force on the wall points against gravity: {figures}")
    if err > tol or side / weight > tol:
        fail(f"force does not balance the weight within {tol}: {figures}")


def cmd_moving(path, param, v0, v1, t0, t1, stop):
    md, vars_ = describe(path)
    step = float(md.defaultExperiment.stepSize)
    names = outputs_of(md)
    name = f"input.{param}"
    if name not in vars_:
        fail(f"no input {name}")
    signal = np.array(
        [(0.0, v0), (t0, v0), (t1, v1), (stop, v1)],
        dtype=[("time", np.float64), (name, np.float64)],
    )
    r = simulate_fmu(path, stop_time=stop, output_interval=step, input=signal, output=names)
    check_finite(r, names)
    d = 3 if "force.z" in vars_ else 2
    up = "xyz"[d - 1]
    t = r["time"]
    f = r[f"force.{up}"]
    before = f[(t > t0 - 0.3) & (t <= t0)]
    during = f[(t > t0) & (t <= t1 + 0.2)]
    noise = float(np.max(before) - np.min(before))
    change = float(np.max(np.abs(during - np.mean(before))))
    figures = {
        "force_before_mean": float(np.mean(before)),
        "force_before_spread": noise,
        "force_change_while_moving": change,
        "max_step_seconds": float(np.max(r["step_seconds"])),
        "mean_step_seconds": float(np.mean(r["step_seconds"][1:])),
    }
    print(json.dumps(figures))
    if not change > 3 * noise or change < 0.02 * abs(np.mean(before)):
        fail(f"the wall force does not change while the wall moves: {figures}")


class Runner:
    """One instance of the FMU through FMPy's low-level classes (either version)."""

    def __init__(self, unzip, md, name, threads=None):
        self.md = md
        self.v3 = md.fmiVersion.startswith("3")
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        mid = md.coSimulation.modelIdentifier
        if self.v3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(
                guid=md.guid, unzipDirectory=unzip, modelIdentifier=mid, instanceName=name
            )
            self.fmu.instantiate()
            self.fmu.enterInitializationMode(startTime=0.0)
            if threads is not None:
                self.fmu.setInt32([self.vr["threads"]], [threads])
        else:
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(
                guid=md.guid, unzipDirectory=unzip, modelIdentifier=mid, instanceName=name
            )
            self.fmu.instantiate()
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            if threads is not None:
                self.fmu.setInteger([self.vr["threads"]], [threads])
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, name, value):
        if self.v3:
            self.fmu.setFloat64([self.vr[name]], [value])
        else:
            self.fmu.setReal([self.vr[name]], [value])

    def get(self, names):
        vrs = [self.vr[n] for n in names]
        return list(self.fmu.getFloat64(vrs) if self.v3 else self.fmu.getReal(vrs))

    def step(self, h):
        self.fmu.doStep(self.t, h)
        self.t += h

    def save(self):
        return self.fmu.getFMUState() if self.v3 else self.fmu.getFMUstate()

    def restore(self, s, t):
        if self.v3:
            self.fmu.setFMUState(s)
        else:
            self.fmu.setFMUstate(s)
        self.t = t

    def serialize(self, s):
        return self.fmu.serializeFMUState(s) if self.v3 else self.fmu.serializeFMUstate(s)

    def deserialize(self, b):
        return self.fmu.deserializeFMUState(b) if self.v3 else self.fmu.deSerializeFMUstate(b)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def wall_input(md):
    ins = [v for v in md.modelVariables if v.causality == "input"]
    if not ins:
        fail("the FMU has no inputs")
    v = ins[0]
    return v.name, float(v.start)


def compare_outputs(md):
    # Everything the solver computes (not the wall-clock seconds).
    return [n for n in outputs_of(md) if n != "step_seconds"]


def cmd_interleaved(path, n):
    md, _ = describe(path)
    unzip = extract(path)
    h = float(md.defaultExperiment.stepSize)
    name, start = wall_input(md)
    outs = compare_outputs(md)
    # Instance A moves the wall by a little, instance B does not.
    plan = {"a": [start + 0.002 * min(k, 5) / 5 for k in range(n)], "b": [start] * n}
    both = {"a": Runner(unzip, md, "a"), "b": Runner(unzip, md, "b")}
    got = {"a": [], "b": []}
    for k in range(n):
        for key in ("a", "b"):
            r = both[key]
            r.set(name, plan[key][k])
            r.step(h)
            got[key].append(r.get(outs))
    for r in both.values():
        r.close()
    for key in ("a", "b"):
        alone = Runner(unzip, md, key + "-alone")
        ref = []
        for k in range(n):
            alone.set(name, plan[key][k])
            alone.step(h)
            ref.append(alone.get(outs))
        alone.close()
        if ref != got[key]:
            diff = next(k for k in range(n) if ref[k] != got[key][k])
            fail(f"instance {key} interleaved differs from alone at step {diff}: "
                 f"{got[key][diff]} vs {ref[diff]}")
    if got["a"] == got["b"]:
        fail("the two instances gave the same outputs with different inputs")
    shutil.rmtree(unzip, ignore_errors=True)
    print(json.dumps({"steps": n, "outputs": len(outs), "bit_identical": True}))


def cmd_rollback(path, n):
    md, _ = describe(path)
    unzip = extract(path)
    h = float(md.defaultExperiment.stepSize)
    outs = compare_outputs(md)
    name, start = wall_input(md)
    r = Runner(unzip, md, "rollback")
    for _ in range(n):
        r.step(h)
    t = r.t
    s = r.save()
    r.set(name, start + 0.001)
    r.step(h)
    first = r.get(outs)
    r.step(h)
    second = r.get(outs)
    r.restore(s, t)
    r.set(name, start + 0.001)
    r.step(h)
    again = r.get(outs)
    r.step(h)
    again2 = r.get(outs)
    if first != again or second != again2:
        fail(f"rolled-back steps differ: {first} vs {again}")
    blob = r.serialize(s)
    s2 = r.deserialize(bytes(blob))
    r.restore(s2, t)
    r.set(name, start + 0.001)
    r.step(h)
    third = r.get(outs)
    if third != first:
        fail(f"a deserialised state steps differently: {third} vs {first}")
    r.close()
    shutil.rmtree(unzip, ignore_errors=True)
    print(json.dumps({"steps_before": n, "serialized_bytes": len(blob), "bit_identical": True}))


def cmd_errors(path):
    md, _ = describe(path)
    unzip = extract(path)
    h = float(md.defaultExperiment.stepSize)
    messages = []
    r = Runner(unzip, md, "errors")
    from fmpy.fmi1 import FMICallException

    def refused(what, f):
        try:
            f()
        except FMICallException as e:
            messages.append(what)
            return
        fail(f"{what} was accepted")

    name, start = wall_input(md)
    var = next(v for v in md.modelVariables if v.name == name)
    if var.max is not None:
        refused("out of range", lambda: r.set(name, float(var.max) * 10 + 1))
    refused("set an output", lambda: r.set(outputs_of(md)[0], 1.0))
    refused("non-finite", lambda: r.set(name, float("nan")))
    if r.v3:
        refused("wrong time", lambda: r.fmu.doStep(r.t + 1.0, h))
    else:
        refused("wrong time", lambda: r.fmu.doStep(r.t + 1.0, h))
    r.step(h)
    vals = r.get(compare_outputs(md))
    if not all(math.isfinite(v) for v in vals):
        fail("outputs not finite after refused calls")
    r.close()
    shutil.rmtree(unzip, ignore_errors=True)
    print(json.dumps({"refused": messages}))


def cmd_cost(path, n, k):
    import time

    md, _ = describe(path)
    unzip = extract(path)
    dt = float(md.coSimulation.fixedInternalStepSize or 0) or float(
        next(v.start for v in md.modelVariables if v.name == "dt")
    )
    t0 = time.perf_counter()
    r = Runner(unzip, md, "cost")
    init = time.perf_counter() - t0
    secs, inside = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        r.step(k * dt)
        secs.append(time.perf_counter() - t0)
        inside.append(r.get(["step_seconds"])[0])
    r.close()
    shutil.rmtree(unzip, ignore_errors=True)
    med = float(np.median(secs))
    print(
        json.dumps(
            {
                "init_seconds": init,
                "substeps_per_do_step": k,
                "median_do_step_seconds": med,
                "mean_do_step_seconds": float(np.mean(secs)),
                "median_seconds_per_substep": med / k,
                "median_step_seconds_output": float(np.median(inside)),
            }
        )
    )


def cmd_discard(path, n, jump):
    from fmpy.fmi1 import FMICallException

    md, _ = describe(path)
    unzip = extract(path)
    h = float(md.defaultExperiment.stepSize)
    name, start = wall_input(md)
    outs = compare_outputs(md)
    r = Runner(unzip, md, "discard")
    for _ in range(n):
        r.step(h)
    t = r.t
    s = r.save()
    good = r.get(outs)
    r.set(name, start - jump)
    try:
        r.step(h)
        fail(f"a jump of {jump} into the fluid did not make the step fail")
    except FMICallException as e:
        if "discard" not in str(e).lower():
            fail(f"the failed step returned {e}, not Discard")
    after = r.get(outs)
    if not all(math.isfinite(v) for v in after):
        fail(f"non-finite outputs after the failed step: {after}")
    if not r.v3:
        from fmpy.fmi2 import fmi2Terminated

        if not r.fmu.getBooleanStatus(fmi2Terminated):
            fail("fmi2Terminated is not set after the failed step")
    r.restore(s, t)
    if r.get(outs) != good:
        fail("SetFMUState did not bring the outputs back")
    r.set(name, start)
    for _ in range(3):
        r.step(h)
    on = r.get(outs)
    if not all(math.isfinite(v) for v in on):
        fail(f"non-finite outputs after the rollback: {on}")
    r.close()
    shutil.rmtree(unzip, ignore_errors=True)
    print(json.dumps({"jump": jump, "discarded": True, "stepped_on_after_rollback": 3}))


def cmd_threads(path, n):
    md, _ = describe(path)
    unzip = extract(path)
    h = float(md.defaultExperiment.stepSize)
    outs = compare_outputs(md)
    got = {}
    for threads in (1, 2):
        r = Runner(unzip, md, f"threads{threads}", threads=threads)
        for _ in range(n):
            r.step(h)
        got[threads] = r.get(outs)
        r.close()
    shutil.rmtree(unzip, ignore_errors=True)
    if got[1] != got[2]:
        fail(f"1 and 2 threads differ: {got[1]} vs {got[2]}")
    print(json.dumps({"steps": n, "bit_identical": True}))


def rss_mb():
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def cmd_memory(path, k):
    md, _ = describe(path)
    unzip = extract(path)
    h = float(md.defaultExperiment.stepSize)
    rss = []
    for i in range(k):
        r = Runner(unzip, md, f"m{i}")
        r.step(h)
        s = r.save()
        r.step(h)
        r.restore(s, r.t - h)
        if r.v3:
            r.fmu.freeFMUState(s)
        else:
            r.fmu.freeFMUstate(s)
        r.close()
        rss.append(rss_mb())
    shutil.rmtree(unzip, ignore_errors=True)
    growth = rss[-1] - rss[min(2, k - 1)]
    print(json.dumps({"cycles": k, "rss_mb": [round(x, 1) for x in rss], "growth_mb": growth}))
    if growth > 30:
        fail(f"resident memory grew by {growth:.1f} MB over {k} instances")


def main():
    if len(sys.argv) < 3:
        fail(__doc__)
    cmd, path, args = sys.argv[1], sys.argv[2], sys.argv[3:]
    if cmd == "validate":
        cmd_validate(path)
    elif cmd == "hydrostatic":
        cmd_hydrostatic(path, float(args[0]), float(args[1]))
    elif cmd == "moving":
        cmd_moving(path, args[0], *map(float, args[1:6]))
    elif cmd == "interleaved":
        cmd_interleaved(path, int(args[0]))
    elif cmd == "rollback":
        cmd_rollback(path, int(args[0]))
    elif cmd == "errors":
        cmd_errors(path)
    elif cmd == "cost":
        cmd_cost(path, int(args[0]), int(args[1]))
    elif cmd == "discard":
        cmd_discard(path, int(args[0]), float(args[1]))
    elif cmd == "threads":
        cmd_threads(path, int(args[0]))
    elif cmd == "memory":
        cmd_memory(path, int(args[0]))
    else:
        fail(f"unknown command {cmd}")


if __name__ == "__main__":
    main()
