"""Bad arguments raise clear exceptions that name the argument; Rust errors carry their message."""

import numpy as np
import pytest

import hydraulic_arm_control as hac


@pytest.fixture
def mpc():
    m = hac.Mpc(2, 1, 3, input_lower=[-1.0], input_upper=[1.0])
    m.set_model(np.eye(2), [[0.0], [0.1]])
    return m


def test_wrong_shapes_name_the_argument(mpc):
    with pytest.raises(ValueError, match=r"x0: expected shape \(2,\), got \(3,\)"):
        mpc.solve([0.0, 0.0, 0.0], [0.0])
    with pytest.raises(ValueError, match=r"u_prev: expected shape \(1,\), got \(1, 1\)"):
        mpc.solve([0.0, 0.0], [[0.0]])
    with pytest.raises(ValueError, match=r"^a: expected shape \(2, 2\), got \(3, 3\)"):
        mpc.set_model(np.eye(3), [[0.0], [0.1]])
    with pytest.raises(ValueError, match=r"reference: expected shape \(2,\)"):
        mpc.set_reference(np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"state_weight: expected a number, shape \(2,\) or \(2, 2\)"):
        hac.Mpc(2, 1, 3, state_weight=[1.0, 2.0, 3.0])


def test_nan_and_non_numbers_name_the_argument(mpc):
    with pytest.raises(ValueError, match=r"x0: element \[1\] is NaN, must be finite"):
        mpc.solve([0.0, np.nan], [0.0])
    with pytest.raises(ValueError, match=r"^b: element \[1, 0\] is inf, must be finite"):
        mpc.set_model(np.eye(2), [[0.0], [np.inf]])
    with pytest.raises(ValueError, match=r"x0: expected an array of numbers, got a str"):
        mpc.solve("abc", [0.0])
    with pytest.raises(ValueError, match=r"x0: expected an array of numbers, got None"):
        mpc.solve(None, [0.0])
    with pytest.raises(ValueError, match=r"input_lower: element \[0\] is NaN"):
        hac.Mpc(2, 1, 3, input_lower=[np.nan])


def test_rust_errors_carry_their_message():
    # an input box that excludes every input: mpc-core names the field
    with pytest.raises(hac.Error, match="input_limits"):
        hac.Mpc(2, 1, 3, input_lower=[1.0], input_upper=[-1.0])
    with pytest.raises(hac.Error, match="horizon"):
        hac.Mpc(2, 1, 0)
    with pytest.raises(ValueError, match="backend: 'osqp' is not one of"):
        hac.Mpc(2, 1, 3, backend="osqp")


def test_missing_and_bad_files(tmp_path, root):
    with pytest.raises(FileNotFoundError, match=r"path: no such file: .*nowhere\.ron"):
        hac.run_scenario(tmp_path / "nowhere.ron")
    with pytest.raises(FileNotFoundError, match="scenario: no such file"):
        hac.SimulatedMachine(str(tmp_path / "nowhere.ron"))
    with pytest.raises(FileNotFoundError, match="problem: no such file"):
        hac.sample(tmp_path / "nowhere.ron", 4)
    bad = tmp_path / "bad.ron"
    bad.write_text("(name: \"x\", control_interval_s: -1.0)\n")
    with pytest.raises(hac.Error, match="bad.ron"):
        hac.run_scenario(bad)
    # an error in a file the scenario names: the message names that file
    text = (root / "scenarios/square/nominal.ron").read_text()
    moved = tmp_path / "moved.ron"
    moved.write_text(text)
    with pytest.raises(hac.Error, match="dxr.ron"):
        hac.CartesianController(moved)


def test_morris_arguments(tmp_path):
    problem = {"names": ["a", "b"], "bounds": [[0.0, 1.0], [1.0, 10.0]], "scales": ["linear", "log"]}
    design = hac.sample(problem, 5, seed=2)
    y = design[:, 0] + np.log(design[:, 1])
    with pytest.raises(ValueError, match=r"outputs: expected shape \(15,\) or \(15, metrics\)"):
        hac.analyze(problem, design, y[:-1])
    with pytest.raises(ValueError, match=r"design: expected shape \(runs, 2\)"):
        hac.analyze(problem, design[:, :1], y)
    with pytest.raises(ValueError, match=r"design: element \[0, 1\] is NaN"):
        broken = design.copy()
        broken[0, 1] = np.nan
        hac.analyze(problem, broken, y)
    with pytest.raises(ValueError, match="design: .*outside"):
        hac.analyze(problem, design * 20.0, y)
    with pytest.raises(ValueError, match=r"problem\['bounds'\]: expected shape \(2, 2\)"):
        hac.sample({"names": ["a", "b"], "bounds": [[0.0, 1.0]]}, 4)
    with pytest.raises(ValueError, match=r"problem\['scales'\]\[1\]: 'ln' is not"):
        hac.sample({"names": ["a", "b"], "bounds": [[0, 1], [1, 2]], "scales": ["linear", "ln"]}, 4)
    with pytest.raises(hac.Error, match="min"):
        hac.sample({"names": ["a"], "bounds": [[1.0, 0.0]]}, 4)
    with pytest.raises(ValueError, match="r: must be at least 1"):
        hac.sample(problem, 0)


def test_update_takes_the_model_whole(mpc):
    with pytest.raises(ValueError, match="a, b: give both or neither"):
        mpc.update(a=np.eye(2))
    with pytest.raises(ValueError, match=r"^a_c: expected shape \(2, 2\)"):
        mpc.set_continuous_model(np.eye(3), [[0.0], [1.0]], 0.1)
    with pytest.raises(ValueError, match="interval: inf is not a finite number"):
        mpc.set_continuous_model(np.eye(2), [[0.0], [1.0]], float("inf"))
    with pytest.raises(hac.Error, match="stage"):
        mpc.set_reference([0.0, 0.0], stage=0)  # references are for stages 1..=N
