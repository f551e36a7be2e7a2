"""A co-simulation master for the project's two FMUs, written on FMPy's FMI 2.0 API: the
simulated machine (hydraulic_arm_machine.fmu) and the controller (hydraulic_arm_controller.fmu)
connected in a loop, stepped as sim-harness's closed loop steps them.

One control interval k at t = k h, in the order of `closed_loop::Stepper::step`:
  1. the machine's outputs at t (its true state: lengths, pressures, the tool pose);
  2. the controller's inputs: that measurement and the operator's command for [t, t + h);
  3. fmi2DoStep of the controller from t: one control step at t, its valve command held as its
     outputs over the interval;
  4. the machine's inputs: that valve command (and the tool load);
  5. fmi2DoStep of the machine from t over h: the plant integrated with the inputs held.
Stepping the controller before the machine (Gauss-Seidel) gives the machine the command computed
from the measurement at t in the same interval, as the native loop does.

The operator's commands come from the caller (e.g. `hydraulic_arm_control.operator_commands`
for a scenario's script, or a joystick).
"""

from ctypes import byref

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    free,
)
from fmpy.logging import addLoggerProxy

CYLINDERS = range(1, 5)


class Fmu:
    """One instance of an FMU archive, its variables by name, its log kept in `messages`
    (status, category, text)."""

    def __init__(self, path, instance_name):
        self.description = read_model_description(str(path))
        self.directory = extract(str(path))
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.messages = []
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # FMPy's proxy formats the logger's printf-style arguments into one text.
        addLoggerProxy(byref(callbacks))
        self._callbacks = callbacks  # kept alive as long as the instance
        self.slave = FMU2Slave(
            guid=self.description.guid,
            unzipDirectory=self.directory,
            modelIdentifier=self.description.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )

    def _log(self, _env, _name, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def instantiate(self):
        self.slave.instantiate(callbacks=self._callbacks)

    def vr(self, names):
        return [self.variables[n].valueReference for n in names]

    def get(self, names):
        return np.array(self.slave.getReal(self.vr(names)))

    def set(self, names, values):
        self.slave.setReal(self.vr(names), [float(v) for v in values])

    def initialize(self, start_time=0.0, strings=None, booleans=None):
        """setupExperiment, initialization mode with the given parameters set, exit."""
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        for name, value in (strings or {}).items():
            self.slave.setString(self.vr([name]), [str(value)])
        for name, value in (booleans or {}).items():
            self.slave.setBoolean(self.vr([name]), [bool(value)])
        self.slave.exitInitializationMode()

    def close(self):
        self.slave.terminate()
        self.slave.freeInstance()


MEASUREMENT = (
    [f"length_{i}" for i in CYLINDERS]
    + [f"cap_pressure_{i}" for i in CYLINDERS]
    + [f"rod_pressure_{i}" for i in CYLINDERS]
    + ["supply_pressure", "load_sense_pressure"]
)
POSE = ["tool_x", "tool_z", "tool_pitch"]
COMMAND = ["command_x", "command_z", "command_pitch"]
VALVES = [f"valve_flow_reference_{i}" for i in CYLINDERS]


def cosimulate(machine_fmu, controller_fmu, commands, h, tool_load=0.0, scheme="gauss-seidel"):
    """Runs the two FMUs in a loop for len(commands) control intervals of h seconds; returns
    a dict of arrays, one row per interval k (the state at t_k and the command over it): time,
    pose (k, 3), lengths (k, 4), valves (k, 4) (the command the machine got over the interval).

    scheme "gauss-seidel" (the native loop's order, see the module's docs) steps the controller
    first and gives the machine its new command; "jacobi" exchanges the values only between
    steps, so the machine gets the command of the interval before (a loop with one interval
    more delay, for comparison)."""
    if scheme not in ("gauss-seidel", "jacobi"):
        raise ValueError(f"scheme: {scheme!r}, expected 'gauss-seidel' or 'jacobi'")
    machine = Fmu(machine_fmu, "machine")
    controller = Fmu(controller_fmu, "controller")
    machine.instantiate()
    controller.instantiate()
    machine.initialize()
    controller.initialize()
    machine.set(["tool_load"], [tool_load])
    steps = len(commands)
    out = {
        "time": np.empty(steps),
        "pose": np.empty((steps, 3)),
        "lengths": np.empty((steps, 4)),
        "valves": np.empty((steps, 4)),
    }
    held = np.zeros(4)  # the controller's outputs before its first step
    try:
        for k in range(steps):
            t = k * h
            measurement = machine.get(MEASUREMENT)
            out["time"][k] = t
            out["pose"][k] = machine.get(POSE)
            out["lengths"][k] = measurement[:4]
            controller.set(MEASUREMENT + COMMAND, list(measurement) + list(commands[k]))
            if scheme == "jacobi":
                machine.set(VALVES, held)
                out["valves"][k] = held
            controller.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            held = controller.get(VALVES)
            if scheme == "gauss-seidel":
                machine.set(VALVES, held)
                out["valves"][k] = held
            machine.slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    finally:
        machine.close()
        controller.close()
    return out
