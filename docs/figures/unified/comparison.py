"""The comparison table of docs/unified-mpc.md from a `cargo xtask square --all` output folder:
`python3 docs/figures/unified/comparison.py target/square docs/figures/unified/comparison.csv`
writes the CSV (SI) and prints the markdown table (mm, mrad, L/min)."""
import json, csv, sys
root, out_csv = sys.argv[1], sys.argv[2]
pairs = [("nominal", "unified"), ("noise", "unified_noise"),
         ("large_model_error", "unified_large_model_error"),
         ("reversal", "unified_reversal"), ("cartesian_limit", "unified_cartesian_limit"),
         ("open_loop_ik", "unified_open_loop_ik"),
         ("large_model_error_open_loop", "unified_large_model_error_open_loop")]
fields = ["path", "controller", "case", "completed", "max_error_x_mm", "max_error_z_mm",
          "rms_error_x_mm", "rms_error_z_mm", "max_pitch_error_mrad", "max_x_beyond_limit_mm",
          "max_sum_flows_l_min", "flow_reference_total_variation_l_min",
          "pump_energy_kj", "step_p50_us", "step_p99_us", "step_max_us", "failures", "safe_stops"]
rows = []
for cascade, unified in pairs:
    for case, ctl in ((cascade, "cascade"), (unified, "unified")):
        d = json.load(open(f"{root}/{case}/summary.json"))
        xs, maxx = [], -1e9
        with open(f"{root}/{case}/trajectory.csv") as f:
            for row in csv.DictReader(f):
                xs.append(float(row["ik_us"]) + float(row["mpc_us"]))
                maxx = max(maxx, float(row["pose_x_m"]))
        xs.sort()
        q = lambda p: xs[min(len(xs) - 1, int(p * len(xs)))]
        rows.append({
            "path": cascade, "controller": ctl, "case": case,
            "completed": "yes" if d["completed"] else "no",
            "max_error_x_mm": 1e3 * d["max_abs_position_error_m"]["x"],
            "max_error_z_mm": 1e3 * d["max_abs_position_error_m"]["z"],
            "rms_error_x_mm": 1e3 * d["rms_position_error_m"]["x"],
            "rms_error_z_mm": 1e3 * d["rms_position_error_m"]["z"],
            "max_pitch_error_mrad": 1e3 * d["max_abs_pitch_error_rad"],
            "max_x_beyond_limit_mm": 1e3 * (maxx - 3.3) if cascade == "cartesian_limit" else None,
            "max_sum_flows_l_min": 6e4 * d["max_sum_abs_flow_m3_s"],
            "flow_reference_total_variation_l_min": 6e4 * d["flow_reference_total_variation_m3_s"],
            "pump_energy_kj": 1e-3 * d["energy"]["pump_energy_j"],
            "step_p50_us": q(0.5), "step_p99_us": q(0.99), "step_max_us": xs[-1],
            "failures": d["solver_failures"] + d["ik_failures"],
            "safe_stops": d["safe_stops"],
        })
# The CSV in SI (m, rad, m^3/s; step times in us as summary.json's timing_us).
si = {"_mm": ("_m", 1e-3), "_mrad": ("_rad", 1e-3), "_l_min": ("_m3_s", 1.0 / 6e4),
      "_kj": ("_j", 1e3)}
def si_name(k):
    for suffix, (new, _) in si.items():
        if k.endswith(suffix):
            return k[: -len(suffix)] + new
    return k
def si_value(k, v):
    for suffix, (_, factor) in si.items():
        if k.endswith(suffix) and v is not None:
            return v * factor
    return v
with open(out_csv, "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=[si_name(k) for k in fields])
    w.writeheader()
    for r in rows:
        w.writerow({si_name(k): ("" if v is None else (f"{si_value(k, v):.6g}" if isinstance(v, float) else v)) for k, v in r.items()})
def fmt(v, p=2):
    return "-" if v is None else f"{v:.{p}f}"
print("| path | controller | completed | max error x / z [mm] | RMS error x / z [mm] | max pitch error [mrad] | max x beyond the 3.3 m limit [mm] | max sum of flows [L/min] | flow reference total variation [L/min] | pump energy [kJ] | time per step p50 / p99 [us] | failures | safe stops |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
for r in rows:
    print(f"| {r['path']} | {r['controller']} | {r['completed']} | {fmt(r['max_error_x_mm'])} / {fmt(r['max_error_z_mm'])} | {fmt(r['rms_error_x_mm'])} / {fmt(r['rms_error_z_mm'])} | {fmt(r['max_pitch_error_mrad'],1)} | {fmt(r['max_x_beyond_limit_mm'],1)} | {fmt(r['max_sum_flows_l_min'])} | {fmt(r['flow_reference_total_variation_l_min'],0)} | {fmt(r['pump_energy_kj'])} | {r['step_p50_us']:.0f} / {r['step_p99_us']:.0f} | {r['failures']} | {r['safe_stops']} |")
