"""The two FMUs of `cargo xtask fmu` under FMPy: both pass FMPy's validation and simulate on
their own; connected in a loop (cosim.py) they reproduce the native nominal square
(`run_scenario`, which the Python module's tests show equal to `cargo xtask square`) to 1e-9 m;
a bad parameter or call is fmi2Error with a logged message naming it, and the process lives on.

`cargo xtask test --stage fmu` builds the FMUs into target/fmu (HAC_FMU_DIR) and runs this.
"""

import os
import pathlib
import sys

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

import hydraulic_arm_control as hac

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from cosim import COMMAND, CYLINDERS, MEASUREMENT, VALVES, Fmu, cosimulate  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[3]
FMU_DIR = pathlib.Path(os.environ.get("HAC_FMU_DIR", ROOT / "target/fmu"))
MACHINE = FMU_DIR / "hydraulic_arm_machine.fmu"
CONTROLLER = FMU_DIR / "hydraulic_arm_controller.fmu"
NOMINAL = ROOT / "scenarios/square/nominal.ron"
FMI2_ERROR = 3


@pytest.mark.parametrize("fmu", [MACHINE, CONTROLLER], ids=["machine", "controller"])
def test_fmpy_validates_the_fmu(fmu):
    problems = validate_fmu(str(fmu))
    print(f"{fmu.name}: FMPy validate_fmu found {len(problems)} problems {problems}")
    assert problems == []


def test_fmpy_simulates_each_fmu_on_its_own():
    machine = simulate_fmu(str(MACHINE), stop_time=0.4, step_size=0.02, output_interval=0.02)
    # No flow commanded: the machine stays at its start within a micrometre.
    lengths = np.column_stack([machine[f"length_{i}"] for i in CYLINDERS])
    assert np.all(np.isfinite(lengths)) and np.abs(lengths - lengths[0]).max() < 1e-6
    controller = simulate_fmu(str(CONTROLLER), stop_time=0.4, step_size=0.02, output_interval=0.02)
    valves = np.column_stack([controller[f"valve_flow_reference_{i}"] for i in CYLINDERS])
    assert np.all(np.isfinite(valves))


@pytest.fixture(scope="module")
def runs():
    native, summary = hac.run_scenario(NOMINAL)
    commands = hac.operator_commands(NOMINAL)
    assert summary["completed"] and summary["steps"] == len(commands)
    fmu = cosimulate(MACHINE, CONTROLLER, commands, h=0.02)
    return native, fmu


def test_the_loop_of_the_two_fmus_reproduces_the_native_square(runs):
    native, fmu = runs
    np.testing.assert_array_equal(fmu["time"], native["time_s"])
    pose = np.column_stack([native["pose_x_m"], native["pose_z_m"]])
    lengths = np.column_stack([native[f"length{i}_m"] for i in CYLINDERS])
    valves = np.column_stack([native[f"flow_reference{i}_m3_s"] for i in CYLINDERS])
    position = np.abs(fmu["pose"][:, :2] - pose).max()
    length = np.abs(fmu["lengths"] - lengths).max()
    flow = np.abs(fmu["valves"] - valves).max()
    print(f"co-simulation against the native run over {len(pose)} intervals: largest tool "
          f"position difference {position:.3e} m, cylinder length {length:.3e} m, valve command "
          f"{flow:.3e} m^3/s")
    assert position <= 1e-9 and length <= 1e-9
    # the square was driven: 0.8 m in x and z
    assert np.ptp(pose[:, 0]) > 0.75 and np.ptp(pose[:, 1]) > 0.75
    plot(native, fmu, FMU_DIR / "cosim.png", position)


def plot(native, fmu, path, position):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(11, 4.6))
    ax.plot(native["reference_x_m"], native["reference_z_m"], color="0.6", lw=1, ls="--",
            label="operator's path")
    ax.plot(native["pose_x_m"], native["pose_z_m"], color="tab:blue", lw=4, alpha=0.5,
            label="native closed loop (cargo xtask square)")
    ax.plot(fmu["pose"][:, 0], fmu["pose"][:, 1], color="tab:red", lw=1.2,
            label="FMPy: machine FMU + controller FMU")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")
    ax.legend(loc="center", fontsize=8)
    ax.set_title("nominal square: tool path")
    diff = np.hypot(fmu["pose"][:, 0] - native["pose_x_m"], fmu["pose"][:, 1] - native["pose_z_m"])
    ax_err.plot(native["time_s"], diff * 1e9, color="tab:red", lw=1)
    ax_err.set_xlabel("t [s]")
    ax_err.set_ylabel("|FMPy - native| tool position [nm]")
    ax_err.set_title(f"largest difference {position:.2e} m (limit 1e-9 m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def test_a_jacobi_master_is_a_loop_with_one_interval_more_delay(runs):
    native, _ = runs
    commands = hac.operator_commands(NOMINAL)
    jacobi = cosimulate(MACHINE, CONTROLLER, commands, h=0.02, scheme="jacobi")
    reference = np.column_stack([native["reference_x_m"], native["reference_z_m"]])
    pose = np.column_stack([native["pose_x_m"], native["pose_z_m"]])
    difference = np.abs(jacobi["pose"][:, :2] - pose).max()
    tracking = np.abs(jacobi["pose"][:, :2] - reference).max(axis=0)
    native_tracking = np.abs(pose - reference).max(axis=0)
    print(f"Jacobi master: largest difference from the native run {difference:.3e} m; largest "
          f"x / z error {tracking[0] * 1e3:.1f} / {tracking[1] * 1e3:.1f} mm (native "
          f"{native_tracking[0] * 1e3:.1f} / {native_tracking[1] * 1e3:.1f} mm)")
    # The machine gets each command one interval late: not the native loop, but still the
    # square, a little worse tracked.
    assert difference > 1e-4
    assert np.all(tracking > native_tracking) and np.all(tracking < 0.02)
    # In the first interval the machine gets the outputs from before the controller's first step.
    np.testing.assert_array_equal(jacobi["valves"][0], [0.0, 0.0, 0.0, 0.0])


def test_bad_parameters_are_fmi2_errors_with_the_reason_logged(tmp_path):
    # A settings file that is not there.
    controller = Fmu(CONTROLLER, "missing")
    controller.instantiate()
    with pytest.raises(FMICallException) as failure:
        controller.initialize(strings={"settings_file": tmp_path / "missing.ron"})
    assert failure.value.status == FMI2_ERROR
    assert any(s == FMI2_ERROR and "settings_file" in m and "missing.ron" in m
               for s, _, m in controller.messages), controller.messages
    controller.slave.freeInstance()
    # A setting outside its domain: the field named.
    bad = tmp_path / "bad.ron"
    bad.write_text("(config: (control_interval_s: 0.02, ik: (interval: 0.02), mpc: (pump_flow_limit: -1.0)))")
    controller = Fmu(CONTROLLER, "bad")
    controller.instantiate()
    with pytest.raises(FMICallException):
        controller.initialize(strings={"settings_file": bad})
    assert any("mpc.pump_flow_limit" in m for _, _, m in controller.messages), controller.messages
    controller.slave.freeInstance()
    # Hydraulics that are not hydraulics.
    machine = Fmu(MACHINE, "swapped")
    machine.instantiate()
    with pytest.raises(FMICallException):
        machine.initialize(strings={"hydraulics_file": "robot.ron"})
    assert any(s == FMI2_ERROR and "hydraulics" in m for s, _, m in machine.messages), machine.messages
    machine.slave.freeInstance()


def test_bad_calls_are_fmi2_errors_and_the_instance_lives_on():
    machine = Fmu(MACHINE, "machine")
    machine.instantiate()
    machine.initialize()
    with pytest.raises(FMICallException):
        machine.set(["tool_load"], [-5.0])
    assert "tool_load: -5 kg" in machine.messages[-1][2]
    with pytest.raises(FMICallException):
        machine.set(["length_1"], [1.0])
    assert "an output cannot be set" in machine.messages[-1][2]
    with pytest.raises(FMICallException):
        machine.slave.setString(machine.vr(["robot_file"]), ["other.ron"])
    assert "before fmi2ExitInitializationMode" in machine.messages[-1][2]
    with pytest.raises(FMICallException):
        machine.slave.getReal([999])
    assert "value reference 999" in machine.messages[-1][2]
    with pytest.raises(FMICallException):
        machine.slave.doStep(currentCommunicationPoint=5.0, communicationStepSize=0.02)
    assert "not the time of the last step's end" in machine.messages[-1][2]
    # The refused calls changed nothing: the machine still steps.
    machine.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.02)
    assert np.all(np.isfinite(machine.get(["tool_x", "tool_z"])))
    machine.close()
    controller = Fmu(CONTROLLER, "controller")
    controller.instantiate()
    controller.initialize()
    with pytest.raises(FMICallException):
        controller.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    assert "communicationStepSize: 0.01 s" in controller.messages[-1][2]
    controller.slave.freeInstance()
    # A GUID that is not this binary's: no instance, the reason logged.
    wrong = Fmu(CONTROLLER, "wrong")
    wrong.slave.guid = "{00000000-0000-0000-0000-000000000000}"
    with pytest.raises(Exception, match="Failed to instantiate"):
        wrong.instantiate()
    assert any("fmuGUID" in m for _, _, m in wrong.messages), wrong.messages


def test_the_emergency_stop_input_latches_and_releases_on_a_neutral_command():
    machine = Fmu(MACHINE, "machine")
    controller = Fmu(CONTROLLER, "controller")
    machine.instantiate()
    controller.instantiate()
    machine.initialize()
    controller.initialize()
    stop = controller.vr(["operator_stop"])
    latched = controller.vr(["stop_latched"])
    seen = {}
    for k in range(80):
        t = k * 0.02
        # pressed twice: released first with the stick pushed (k = 20), then neutral (k = 35)
        pressed = 10 <= k < 20 or 32 <= k < 35
        command = [0.0, 0.0, 0.0] if 30 <= k < 45 else [0.1, 0.0, 0.0]
        controller.slave.setBoolean(stop, [pressed])
        controller.set(MEASUREMENT + COMMAND, list(machine.get(MEASUREMENT)) + command)
        controller.slave.doStep(currentCommunicationPoint=t, communicationStepSize=0.02)
        valves = controller.get(VALVES)
        seen[k] = (controller.slave.getBoolean(latched)[0], float(np.abs(valves).max()))
        machine.set(VALVES, valves)
        machine.slave.doStep(currentCommunicationPoint=t, communicationStepSize=0.02)
    machine.close()
    controller.close()
    assert seen[5][1] > 1e-6 and not seen[5][0]  # driving
    assert seen[15] == (True, 0.0)  # latched: zero flow
    assert seen[25] == (True, 0.0)  # a release with the stick pushed is refused
    assert seen[33] == (True, 0.0)
    assert not seen[36][0]  # released with the stick neutral
    assert any(flow > 1e-6 for k, (_, flow) in seen.items() if k >= 45)  # drives again
