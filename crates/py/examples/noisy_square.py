"""The noisy square (scenarios/square/noise.ron) from Python: run it, print the errors, plot.

    python crates/py/examples/noisy_square.py [--out noisy_square.png]

Runs the closed loop of thesis section 4.2 with 0.2 mm length and 0.5 bar pressure noise
(hydraulic_arm_control.run_scenario), prints the largest position errors, and writes a PNG with
the tool path against its reference, the tracking errors and the valve flows.
"""

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")  # files only, no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import hydraulic_arm_control as hac  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[3]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=pathlib.Path, default=ROOT / "scenarios/square/noise.ron")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("noisy_square.png"))
    args = parser.parse_args()

    trajectory, summary = hac.run_scenario(args.scenario)
    t = trajectory["time_s"]
    error = summary["max_abs_position_error_m"]
    print(f"{summary['case']}: {summary['steps']} steps, completed: {summary['completed']}")
    print(f"max |error| x {1e3 * error['x']:.1f} mm, z {1e3 * error['z']:.1f} mm")

    fig, (path, errors, flows) = plt.subplots(1, 3, figsize=(15, 4.5))
    path.plot(trajectory["reference_x_m"], trajectory["reference_z_m"], "k--", label="reference")
    path.plot(trajectory["pose_x_m"], trajectory["pose_z_m"], label="tool")
    path.set(xlabel="x [m]", ylabel="z [m]", title="tool path", aspect="equal")
    path.legend()
    for axis in ("x", "z"):
        e = trajectory[f"reference_{axis}_m"] - trajectory[f"pose_{axis}_m"]
        errors.plot(t, 1e3 * e, label=axis)
    errors.set(xlabel="t [s]", ylabel="error [mm]", title="position error")
    errors.legend()
    for i in range(1, 5):
        # L/min in plots, SI inside
        flows.plot(t, 6e4 * trajectory[f"flow_reference{i}_m3_s"], label=f"valve {i}")
    total = np.sum([np.abs(trajectory[f"flow_reference{i}_m3_s"]) for i in range(1, 5)], axis=0)
    flows.plot(t, 6e4 * total, "k", lw=0.8, label="sum |Q|")
    flows.axhline(6e4 * summary["pump_flow_limit_m3_s"], color="r", ls=":", label="pump limit")
    flows.set(xlabel="t [s]", ylabel="flow [L/min]", title="valve flow references")
    flows.legend(fontsize="small")
    fig.suptitle(f"{summary['case']}: max |error| x {1e3 * error['x']:.1f} mm, z {1e3 * error['z']:.1f} mm")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
