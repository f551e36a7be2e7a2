"""`SimulatedMachine` and `CartesianController` in a loop written in Python give the valve
commands of the Rust closed loop (`run_scenario`) step for step; the controller's events."""

import numpy as np
import pytest

import hydraulic_arm_control as hac

STEPS = 150


def test_python_loop_reproduces_the_rust_loop(root):
    scenario = root / "scenarios/square/noise.ron"
    trajectory, _ = hac.run_scenario(scenario)
    machine = hac.SimulatedMachine(scenario)
    controller = hac.CartesianController(scenario)
    h = machine.control_interval
    assert h == controller.control_interval == 0.02
    controller.reset(machine.first_measurement(), ik_lengths=machine.initial_lengths)
    for k in range(STEPS):
        t = k * h
        state = machine.state()
        np.testing.assert_array_equal(
            state["lengths"], [trajectory[f"length{i}_m"][k] for i in range(1, 5)])
        measurement = machine.measure()
        np.testing.assert_array_equal(
            measurement["lengths"], [trajectory[f"measured_length{i}_m"][k] for i in range(1, 5)])
        command = machine.operator_command()
        flows = controller.step(t, measurement, command)
        np.testing.assert_array_equal(
            flows, [trajectory[f"flow_reference{i}_m3_s"][k] for i in range(1, 5)], err_msg=f"step {k}")
        forces = machine.set_inputs(flows)
        np.testing.assert_array_equal(
            forces, [trajectory[f"external_force{i}_n"][k] for i in range(1, 5)])
        machine.advance(h)
    assert machine.interval == STEPS and machine.time == pytest.approx(STEPS * h)
    assert controller.report["mpc_solved"] and not controller.report["safe_stop"]
    # the arm moved: the operator's square has started
    assert np.abs(machine.state()["lengths"] - machine.initial_lengths).max() > 1e-3


def test_a_nan_sample_is_an_event_not_an_error(root):
    scenario = root / "scenarios/square/nominal.ron"
    machine = hac.SimulatedMachine(scenario)
    controller = hac.CartesianController(scenario)
    controller.reset(machine.first_measurement())
    measurement = machine.measure()
    measurement["lengths"][2] = np.nan
    flows = controller.step(0.0, measurement, [0.05, 0.0, 0.0])
    kinds = [e["kind"] for e in controller.events]
    assert "SensorNonFinite" in kinds
    event = controller.events[kinds.index("SensorNonFinite")]
    assert event["cylinder"] == 3 and "SensorNonFinite" in event["message"]
    assert controller.report["rejected"] == [False, False, True, False]
    assert np.all(np.isfinite(flows))
    assert np.abs(flows).sum() <= 0.0005 * (1 + 1e-9)  # the pump limit of the scenario


def test_plain_lengths_are_a_measurement_and_shapes_are_checked(root):
    scenario = root / "scenarios/square/nominal.ron"
    machine = hac.SimulatedMachine(scenario)
    controller = hac.CartesianController(scenario)
    lengths = machine.state()["lengths"]
    controller.reset(lengths)
    flows = controller.step(0.0, lengths, [0.0, 0.0, 0.0])
    assert flows.shape == (4,) and np.all(np.isfinite(flows))
    with pytest.raises(ValueError, match=r"command: expected shape \(3,\), got \(2,\)"):
        controller.step(0.0, lengths, [0.0, 0.0])
    with pytest.raises(ValueError, match=r"measurement: expected shape \(4,\)"):
        controller.step(0.0, lengths[:3], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"measurement\['lengths'\]"):
        controller.step(0.0, {"lengths": [1.0]}, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"flows: expected shape \(4,\)"):
        machine.set_inputs([0.0])
    with pytest.raises(ValueError, match="h: -0.02 must be above zero"):
        machine.advance(-0.02)
    with pytest.raises(ValueError, match="h: NaN is not a finite number"):
        machine.advance(float("nan"))


@pytest.mark.parametrize("name, kind", [("nominal", "cascade"), ("unified", "unified")])
def test_the_controller_is_the_one_the_scenario_names(root, name, kind):
    """`CartesianController(scenario)` builds the controller of the scenario's
    `controller` field and says which; a Python loop with it gives the valve commands of the
    Rust closed loop (which builds the same) step for step."""
    scenario = root / f"scenarios/square/{name}.ron"
    trajectory, _ = hac.run_scenario(scenario)
    machine = hac.SimulatedMachine(scenario)
    controller = hac.CartesianController(scenario)
    assert controller.kind == kind
    h = controller.control_interval
    controller.reset(machine.first_measurement(), ik_lengths=machine.initial_lengths)
    for k in range(STEPS):
        flows = controller.step(k * h, machine.measure(), machine.operator_command())
        np.testing.assert_array_equal(
            flows, [trajectory[f"flow_reference{i}_m3_s"][k] for i in range(1, 5)], err_msg=f"step {k}")
        machine.set_inputs(flows)
        machine.advance(h)
    assert controller.report["mpc_solved"] and not controller.report["safe_stop"]


def test_the_unified_and_the_cascade_scenario_command_differently(root):
    """unified.ron differs from nominal.ron only in its `controller` field: the commands of the
    two Rust runs differ, so the step-for-step equality above tells the two controllers apart."""
    unified, _ = hac.run_scenario(root / "scenarios/square/unified.ron")
    cascade, _ = hac.run_scenario(root / "scenarios/square/nominal.ron")
    differ = max(
        np.abs(unified[f"flow_reference{i}_m3_s"][:STEPS] - cascade[f"flow_reference{i}_m3_s"][:STEPS]).max()
        for i in range(1, 5))
    assert differ > 1e-6  # m^3/s: 0.06 L/min
