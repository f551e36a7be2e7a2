"""Morris from Python against `cargo xtask morris sample|analyze` on the Sobol G function, and
against elementary effects computed here from the design's points (eq 2.58)."""

import csv
import json

import numpy as np
import pytest

import hydraulic_arm_control as hac

# Sobol's G function: parameter i matters less the larger a_i.
A_G = np.array([0.0, 1.0, 4.5, 9.0, 99.0])
NAMES = [f"x{i + 1}" for i in range(len(A_G))]


def sobol_g(design):
    return np.prod((np.abs(4.0 * design - 2.0) + A_G) / (1.0 + A_G), axis=1)


@pytest.fixture(scope="module")
def problem_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("morris") / "g.ron"
    rows = ", ".join(f'(name: "{n}", min: 0.0, max: 1.0, scale: Linear)' for n in NAMES)
    path.write_text(f"(parameters: [{rows}])\n")
    return path


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def test_sample_equals_the_command_line(problem_file, xtask, tmp_path):
    out = tmp_path / "design.csv"
    xtask("morris", "sample", "--problem", problem_file, "--r", 20, "--seed", 7, "--out", out)
    rows = read_csv(out)
    assert rows[0] == NAMES
    expected = np.array([[float(v) for v in row] for row in rows[1:]])
    design = hac.sample(problem_file, 20, seed=7)
    assert design.shape == (20 * (len(NAMES) + 1), len(NAMES))
    np.testing.assert_array_equal(design, expected)
    # the same problem as a SALib-style dict gives the same design
    same = hac.sample({"names": NAMES, "bounds": [[0.0, 1.0]] * len(NAMES)}, 20, seed=7)
    np.testing.assert_array_equal(same, design)


def test_analyze_equals_the_command_line(problem_file, xtask, tmp_path):
    r = 30
    design = hac.sample(problem_file, r, seed=3)
    y = sobol_g(design)
    design_path, outputs_path, plots = tmp_path / "design.csv", tmp_path / "outputs.csv", tmp_path / "plots"
    with open(design_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(NAMES)
        w.writerows([[repr(float(v)) for v in row] for row in design])
    with open(outputs_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["g"])
        w.writerows([[repr(float(v))] for v in y])
    done = xtask("morris", "analyze", "--problem", problem_file, "--design", design_path,
                 "--outputs", outputs_path, "--seed", 5, "--plots", plots)
    report = json.loads(done.stdout)
    result = hac.analyze(problem_file, design, y, seed=5, metrics=["g"])
    assert result["r"] == r == report["r"] and result["k"] == len(NAMES) == report["k"]
    assert result["runs"] == report["runs"] and result["failed_runs"] == 0
    metric = result["metrics"]["g"]
    indices = report["metrics"]["g"]
    for i, p in enumerate(indices):
        assert p["name"] == NAMES[i]
        for key in ("mu", "mu_star", "sigma", "mu_star_conf"):
            assert metric[key][i] == pytest.approx(p[key], rel=1e-12, abs=1e-15), key
        assert metric["n_effects"][i] == p["n_effects"]
    effects = read_csv(plots / "elementary_effects.csv")
    assert effects[0] == ["metric", "trajectory", "parameter", "elementary_effect"]
    for metric_name, t, name, value in effects[1:]:
        assert metric_name == "g"
        assert metric["effects"][int(t) - 1, NAMES.index(name)] == pytest.approx(float(value), rel=1e-12)
    convergence = read_csv(plots / "convergence.csv")
    for row in convergence[1:]:
        n = int(row[1])
        np.testing.assert_allclose(metric["convergence"][n - 1], [float(v) for v in row[2:]], rtol=1e-12)


def test_effects_are_the_differences_along_each_trajectory(problem_file):
    r, k = 25, len(NAMES)
    design = hac.sample(problem_file, r, seed=11)
    y = sobol_g(design)
    effects = hac.analyze(problem_file, design, y)["metrics"]["y"]["effects"]
    for t in range(r):
        rows = design[t * (k + 1):(t + 1) * (k + 1)]
        for j in range(k):
            step = rows[j + 1] - rows[j]
            moved = np.flatnonzero(step)
            assert moved.size == 1
            i = moved[0]
            ee = (y[t * (k + 1) + j + 1] - y[t * (k + 1) + j]) / step[i]
            assert effects[t, i] == pytest.approx(ee, rel=1e-12)
    mu_star = np.abs(effects).mean(axis=0)
    np.testing.assert_allclose(hac.analyze(problem_file, design, y)["metrics"]["y"]["mu_star"], mu_star, rtol=1e-12)
    # G's ranking: smaller a_i, larger mu*
    assert list(np.argsort(-mu_star)) == list(range(k))


def test_failed_runs_and_several_metrics(problem_file):
    design = hac.sample(problem_file, 10, seed=1)
    y = sobol_g(design)
    outputs = np.column_stack([y, 2 * y])
    outputs[0, 1] = np.nan
    result = hac.analyze(problem_file, design, outputs)
    assert set(result["metrics"]) == {"y1", "y2"}
    assert result["failed_runs"] == 1
    one, two = result["metrics"]["y1"], result["metrics"]["y2"]
    # the NaN run removes the one effect it enters: that of the first parameter trajectory 1 moves
    moved = int(np.flatnonzero(design[1] - design[0])[0])
    lost = [i for i in range(len(NAMES)) if two["n_effects"][i] != one["n_effects"][i]]
    assert lost == [moved] and two["n_effects"][moved] == one["n_effects"][moved] - 1
    assert np.isnan(two["effects"][0, moved]) and np.all(np.isfinite(one["effects"]))
    kept = [i for i in range(len(NAMES)) if i != moved]
    np.testing.assert_allclose(two["mu_star"][kept], 2 * one["mu_star"][kept], rtol=1e-12)
