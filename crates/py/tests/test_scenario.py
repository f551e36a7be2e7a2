"""`run_scenario` gives what `cargo xtask square --scenario F --out DIR` writes: the same
summary.json (timing aside) and the same trajectory.csv columns and numbers."""

import csv
import json

import numpy as np
import pytest

import hydraulic_arm_control as hac

# Wall-clock figures differ from run to run.
TIMING_FIELDS = {"timing_us", "real_time_factor"}
TIMING_COLUMNS = {"ik_us", "mpc_us", "plant_us"}


@pytest.fixture(scope="module")
def noise_run(root):
    return hac.run_scenario(root / "scenarios/square/noise.ron")


def test_summary_and_trajectory_equal_the_command_line(noise_run, xtask, root, tmp_path):
    xtask("square", "--scenario", root / "scenarios/square/noise.ron", "--out", tmp_path)
    written = json.loads((tmp_path / "noise" / "summary.json").read_text())
    trajectory, summary = noise_run
    assert set(summary) == set(written)
    for key in written:
        if key not in TIMING_FIELDS:
            assert summary[key] == written[key], key
    assert summary["case"] == "noise" and summary["completed"] is True
    with open(tmp_path / "noise" / "trajectory.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == hac.trajectory_columns() == list(trajectory)
    data = np.array([[float(v) for v in row] for row in rows[1:]])
    assert data.shape == (summary["steps"], len(rows[0]))
    for j, name in enumerate(rows[0]):
        assert trajectory[name].dtype == np.float64 and trajectory[name].shape == (summary["steps"],)
        if name not in TIMING_COLUMNS:
            # trajectory.csv writes the shortest form that reads back exactly
            np.testing.assert_array_equal(trajectory[name], data[:, j], err_msg=name)


def test_summary_figures_follow_from_the_trajectory(noise_run):
    trajectory, summary = noise_run
    error_x = np.abs(trajectory["reference_x_m"] - trajectory["pose_x_m"]).max()
    error_z = np.abs(trajectory["reference_z_m"] - trajectory["pose_z_m"]).max()
    assert summary["max_abs_position_error_m"]["x"] == pytest.approx(error_x, rel=1e-9)
    assert summary["max_abs_position_error_m"]["z"] == pytest.approx(error_z, rel=1e-9)
    flows = np.column_stack([trajectory[f"flow_reference{i}_m3_s"] for i in range(1, 5)])
    assert np.abs(flows).sum(axis=1).max() <= summary["pump_flow_limit_m3_s"] * (1 + 1e-9)
    assert set(np.unique(trajectory["mpc_solved"])) <= {0.0, 1.0}


def test_operator_commands_are_the_commands_the_loop_recorded(noise_run, root):
    trajectory, summary = noise_run
    commands = hac.operator_commands(root / "scenarios/square/noise.ron")
    assert commands.shape == (summary["steps"], 3) and commands.dtype == np.float64
    # trajectory.csv's command columns: the operator's command over each interval (no operator
    # fault in this scenario)
    recorded = np.column_stack(
        [trajectory[f"command_{c}"] for c in ("x_m_s", "z_m_s", "pitch_rad_s")])
    np.testing.assert_array_equal(commands, recorded)
    # the square: still for the 0.5 s hold (25 intervals), then +x at 0.1 m/s
    assert commands[24].tolist() == [0.0, 0.0, 0.0] and commands[25].tolist() == [0.1, 0.0, 0.0]
