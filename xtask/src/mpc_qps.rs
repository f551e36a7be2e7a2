//! `cargo xtask mpc-qps --out DIR`: the recorded MPC steps of `mpc-core`'s benchmark written as
//! QPs in OSQP's form, so that any QP solver can be given exactly the problems the benchmark
//! times, with the certified optimum of each to compare against.
//!
//! The steps are those of `crates/mpc-core/benches/mpc_step.rs`: the thesis-sized problem (four
//! cylinders, first-order model of eq 3.26, N = 10, weights of section 4.2, soft stroke and
//! flow limits, valve box, pump limit), 300 steps of the closed loop on a sinusoidal reference,
//! recorded with Clarabel at 1e-10. The problem and the recording are the benchmark's own: this
//! module includes mpc-core's test helper `crates/mpc-core/tests/common/hydraulic.rs` by
//! `#[path]`, so both use one copy.
//!
//! Files in DIR:
//! - `step_NNN.json`, one per step:
//!   `minimize 1/2 x'Px + q'x subject to l <= Ax <= u`, with `P` (upper triangle, diagonal
//!   included) and `A` in compressed sparse column form (`nrows`, `ncols`, `colptr`, `rowval`,
//!   `nzval`, zero-based, as OSQP's `csc`), `q`, `l`, `u` (`-1e30` is minus infinity, OSQP's
//!   `OSQP_INFTY`), `rows` (what each row of `A` is), `scaling` and `certified`;
//! - `index.json`: the list of files and the sizes;
//! - `README.md`: this description.
//!
//! The QP is `mpc-core`'s condensed form (`Mpc::export_qp`): `x = [u~_0..u~_9, eps~_1..eps~_10]`,
//! the 40 scaled valve-flow references and 80 scaled slacks of the soft state limits (the states
//! eliminated through the model), the pump limit as its 16 sign rows per stage. Scaling:
//! `scaling.variable_scale[i] * x[i]` is variable `i` in SI units (m^3/s for the inputs, m or
//! m^3/s for a slack), and the objective times `scaling.cost_scale` is the controller's cost
//! (eq 3.73) up to a constant. The input applied at this step is the first
//! `scaling.input_dimension` entries. `certified` holds the exact optimum (`x`, the multipliers
//! `y` of the rows of `A`, both in the scaled form, the objective, the first input in SI units)
//! and its KKT residuals.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args as ClapArgs;
use serde_json::{Value, json};
use sim_harness::mpc_core::nalgebra::DMatrix;
use sim_harness::mpc_core::{Backend, ClarabelSettings, CondensedQp, Mpc, SolverSettings};

/// Arguments of `cargo xtask mpc-qps`.
#[derive(Debug, ClapArgs)]
pub struct Args {
    /// Output folder [default: target/mpc-qps in the workspace].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Number of recorded steps (the benchmark's 300 by default).
    #[arg(long, default_value_t = 300)]
    pub steps: usize,
}

/// OSQP's infinity.
const INFINITY: f64 = 1e30;

// The benchmark's thesis-sized problem and its recorded closed loop: the very file that
// mpc-core's tests, benchmark and example use, so the QPs written here are the bench's steps
// and cannot drift from them.
#[path = "../../crates/mpc-core/tests/common/hydraulic.rs"]
mod hydraulic;

use hydraulic::{load, record_closed_loop as record, thesis_config};

fn recorder() -> Result<Mpc> {
    let settings = SolverSettings {
        backend: Backend::Clarabel,
        tolerance: 1e-10,
        max_iterations: 200,
        clarabel: ClarabelSettings {
            iterative_refinement: true,
        },
        ..SolverSettings::default()
    };
    Ok(Mpc::new(thesis_config(), settings)?)
}

/// A dense matrix in CSC form (`upper`: only entries with row <= column), zeros left out.
fn csc(matrix: &DMatrix<f64>, upper: bool) -> Value {
    let (nrows, ncols) = matrix.shape();
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..ncols {
        let last = if upper { (j + 1).min(nrows) } else { nrows };
        for i in 0..last {
            let value = matrix[(i, j)];
            if value != 0.0 {
                rowval.push(i);
                nzval.push(value);
            }
        }
        colptr.push(rowval.len());
    }
    json!({"nrows": nrows, "ncols": ncols, "colptr": colptr, "rowval": rowval, "nzval": nzval})
}

/// One step's QP file.
fn step_json(index: usize, qp: &CondensedQp) -> Result<Value> {
    let exact = qp
        .certified_solution()
        .with_context(|| format!("certifying step {index}"))?;
    let certificate = exact.certificate;
    let rows: Vec<String> = qp
        .row_kinds
        .iter()
        .map(|kind| format!("{kind:?}"))
        .collect();
    Ok(json!({
        "format": "OSQP: minimize 1/2 x'Px + q'x subject to l <= Ax <= u (P upper triangle, CSC, zero-based)",
        "step": index,
        "n": qp.variables(),
        "m": qp.rows(),
        "P": csc(&qp.hessian, true),
        "q": qp.gradient.as_slice(),
        "A": csc(&qp.constraints, false),
        "l": vec![-INFINITY; qp.rows()],
        "u": qp.upper.iter().map(|value| value.min(INFINITY)).collect::<Vec<_>>(),
        "infinity": INFINITY,
        "rows": rows,
        "scaling": {
            "variable_scale": qp.variable_scale.as_slice(),
            "cost_scale": qp.cost_scale,
            "input_dimension": qp.input_dimension,
        },
        "certified": {
            "x": exact.z.as_slice(),
            "y": exact.multipliers.as_slice(),
            "objective": qp.objective(exact.z.as_slice()),
            "first_input_m3_per_s": qp.first_input(exact.z.as_slice()),
            "kkt": {
                "stationarity": certificate.stationarity,
                "primal_infeasibility": certificate.primal_infeasibility,
                "dual_infeasibility": certificate.dual_infeasibility,
                "complementarity": certificate.complementarity,
            },
        },
    }))
}

fn file_name(index: usize) -> String {
    format!("step_{index:03}.json")
}

/// Records `steps` steps and writes their QPs into `out`; returns the files written.
fn write(out: &Path, steps: usize) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    crate::output::remove_stale(&[&out.join("index.json")])?;
    let mut mpc = recorder()?;
    let records = record(&mut mpc, steps);
    let mut files = Vec::with_capacity(records.len());
    let mut sizes = (0, 0);
    for (index, step) in records.iter().enumerate() {
        load(&mut mpc, step);
        let qp = mpc.export_qp(&step.x0, &step.u_prev)?;
        sizes = (qp.variables(), qp.rows());
        let path = out.join(file_name(index));
        let text = serde_json::to_string(&step_json(index, &qp)?)?;
        crate::output::write_atomically(&path, text + "\n")?;
        files.push(path);
    }
    let names: Vec<String> = (0..records.len()).map(file_name).collect();
    let index = json!({"steps": records.len(), "n": sizes.0, "m": sizes.1, "files": names});
    crate::output::write_atomically(&out.join("README.md"), readme())?;
    crate::output::write_atomically(
        &out.join("index.json"),
        serde_json::to_string_pretty(&index)? + "\n",
    )?;
    Ok(files)
}

fn readme() -> String {
    let docs: Vec<&str> = include_str!("mpc_qps.rs")
        .lines()
        .take_while(|line| line.starts_with("//!"))
        .map(|line| {
            line.trim_start_matches("//!")
                .strip_prefix(' ')
                .unwrap_or("")
        })
        .collect();
    format!("# Recorded MPC QPs\n\n{}\n", docs.join("\n"))
}

/// Writes the files and prints where.
pub fn run(args: Args) -> Result<()> {
    let out = args.out.unwrap_or_else(|| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
            .join("target/mpc-qps")
    });
    let files = write(&out, args.steps)?;
    println!(
        "{} QPs in OSQP form (P upper CSC, A CSC, q, l, u, scaling, certified optimum) in {}",
        files.len(),
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::hydraulic::VALVE_FLOW_MAX;
    use super::*;
    use sim_harness::mpc_core::nalgebra::DVector;

    /// Reads a CSC object back into a dense matrix, checking its structure.
    fn dense(value: &Value, upper: bool) -> Result<DMatrix<f64>> {
        let numbers = |key: &str| -> Result<Vec<f64>> {
            value[key]
                .as_array()
                .with_context(|| format!("{key} missing"))?
                .iter()
                .map(|v| v.as_f64().with_context(|| format!("{key}: not a number")))
                .collect()
        };
        let nrows = value["nrows"].as_u64().context("nrows")? as usize;
        let ncols = value["ncols"].as_u64().context("ncols")? as usize;
        let colptr = numbers("colptr")?;
        let rowval = numbers("rowval")?;
        let nzval = numbers("nzval")?;
        assert_eq!(colptr.len(), ncols + 1);
        assert_eq!(rowval.len(), nzval.len());
        let mut matrix = DMatrix::zeros(nrows, ncols);
        for j in 0..ncols {
            assert!(colptr[j] <= colptr[j + 1]);
            for k in colptr[j] as usize..colptr[j + 1] as usize {
                let i = rowval[k] as usize;
                assert!(i < nrows && (!upper || i <= j), "entry ({i}, {j})");
                matrix[(i, j)] = nzval[k];
                if upper && i != j {
                    matrix[(j, i)] = nzval[k];
                }
            }
        }
        Ok(matrix)
    }

    fn vector(value: &Value) -> Result<DVector<f64>> {
        let values: Vec<f64> = value
            .as_array()
            .context("not an array")?
            .iter()
            .map(|v| v.as_f64().context("not a number"))
            .collect::<Result<_>>()?;
        Ok(DVector::from_vec(values))
    }

    /// The files read back and solved (certified optimum of the QP rebuilt from them) give the
    /// first input that `mpc-core`'s active-set backend computes for the same step from the
    /// controller's own data: the format, the upper-triangle convention and the scaling are
    /// right.
    #[test]
    fn written_qps_read_back_and_solve_to_the_controllers_input() -> Result<()> {
        let dir = std::env::temp_dir().join(format!("xtask-mpc-qps-{}", std::process::id()));
        let steps = 24;
        let files = write(&dir, steps)?;
        assert_eq!(files.len(), steps);
        let mut recorder = recorder()?;
        let records = record(&mut recorder, steps);
        let mut active_set = Mpc::new(
            thesis_config(),
            SolverSettings {
                backend: Backend::ActiveSet,
                ..SolverSettings::default()
            },
        )?;
        for (path, step) in files.iter().zip(&records) {
            let value: Value = serde_json::from_str(&std::fs::read_to_string(path)?)?;
            let p = dense(&value["P"], true)?;
            let a = dense(&value["A"], false)?;
            let q = vector(&value["q"])?;
            let l = vector(&value["l"])?;
            let u = vector(&value["u"])?;
            assert!(l.iter().all(|bound| *bound == -INFINITY));
            let qp = CondensedQp::new(p, q, a, u)?;
            let solution = qp.certified_solution()?;
            assert!(
                solution.certificate.holds(1e-9),
                "{:?}",
                solution.certificate
            );
            let scale = vector(&value["scaling"]["variable_scale"])?;
            let m = value["scaling"]["input_dimension"].as_u64().context("m")? as usize;
            load(&mut active_set, step);
            let expected = active_set
                .solve(&step.x0, &step.u_prev)
                .map_err(|failure| anyhow::anyhow!("{}", failure.error))?
                .first_input()
                .to_vec();
            for i in 0..m {
                let from_file = solution.z[i] * scale[i];
                assert!(
                    (from_file - expected[i]).abs() <= 1e-9 * VALVE_FLOW_MAX,
                    "{}: u0[{i}] = {from_file} from the file, {} from the controller",
                    path.display(),
                    expected[i]
                );
            }
        }
        let index: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("index.json"))?)?;
        assert_eq!(index["steps"].as_u64(), Some(steps as u64));
        assert!(std::fs::read_to_string(dir.join("README.md"))?.contains("OSQP"));
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
