//! The whole-machine robustness study on the short noisy square: the point reaches
//! the plant only (the controller keeps its model), a run at the scenario's own values is the
//! scenario's run, the outputs are bit-identical for any thread count, and shards stack to the
//! outputs of one process.

use std::path::{Path, PathBuf};

use sensitivity::morris::{AnalysisSettings, MorrisSettings};
use sensitivity::{Parameter, ParameterSpace, Scale, Shard, Table};
use sim_harness::closed_loop;
use sim_harness::robustness::{MachineStudy, StudyDesign, analyse, run_metrics};
use sim_harness::scenario::Setup;

type Result<T = ()> = std::result::Result<T, Box<dyn std::error::Error>>;

fn scenarios() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/robustness")
}

fn small_study() -> Result<MachineStudy> {
    Ok(MachineStudy::load(&scenarios().join("small.ron"))?)
}

fn bits(t: &Table) -> Vec<u64> {
    t.data().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn the_point_changes_the_plant_and_not_the_controller() -> Result {
    let study = small_study()?;
    let names = study.space().names();
    assert_eq!(names, ["tau_v.1", "c_l.2", "tool_mass", "length_std"]);
    let setup = study.setup_at(&[0.07, 2e-12, 140.0, 3e-4])?;
    let base = study.setup();
    let (plant, nominal) = (&setup.plant_hydraulics, &setup.nominal_hydraulics);
    assert_eq!(plant.actuators[0].valve.time_constant, 0.07);
    assert_eq!(plant.actuators[1].cylinder.leakage, 2e-12);
    for i in [1, 2, 3] {
        assert_eq!(
            plant.actuators[i].valve.time_constant,
            base.plant_hydraulics.actuators[i].valve.time_constant
        );
    }
    assert_eq!(plant.actuators[0].cylinder.leakage, 3e-16);
    assert_eq!(*nominal, base.nominal_hydraulics, "the controller's model");
    assert_eq!(setup.robot.description().tool.mass, 140.0);
    // The tool's inertia scales with its mass (the shape kept): 4.1 kg m^2 at 100 kg.
    assert!((setup.robot.description().tool.inertia - 4.1 * 1.4).abs() < 1e-12);
    assert_eq!(setup.scenario.sensors.length_std_m, 3e-4);
    // The controller's data sheet is the scenario's, not the point's.
    assert_eq!(
        study
            .setup()
            .scenario
            .controller_config()
            .sensors
            .length_std_m,
        2e-4
    );
    Ok(())
}

#[test]
fn a_run_at_the_scenarios_own_values_is_the_scenarios_run() -> Result {
    let study = small_study()?;
    // tau_v.1, c_l.2, tool_mass, length_std as scenarios/robustness/short_square.ron has them.
    let own = [0.125, 3e-16, 100.0, 2e-4];
    let metrics = study.metrics(&own)?;
    let setup = Setup::load(&scenarios().join("short_square.ron"))?;
    let run = closed_loop::run(&setup, &mut |_| {})?;
    assert_eq!(metrics, run_metrics(&run).to_vec());
    // The metrics from the records agree with the summary's per-axis figures.
    let s = &run.summary;
    assert!(s.completed && metrics[2] == 1.0);
    let axis_max = s
        .max_abs_position_error_m
        .x
        .max(s.max_abs_position_error_m.z);
    assert!(metrics[0] >= axis_max && metrics[0] <= axis_max * 2f64.sqrt() + 1e-12);
    let rms = s.rms_position_error_m.x.hypot(s.rms_position_error_m.z);
    assert!(
        (metrics[1] - rms).abs() < 1e-9 * rms.max(1e-9),
        "{} {rms}",
        metrics[1]
    );
    assert!(metrics[0] > 1e-4 && metrics[0] < 0.05, "{metrics:?}");
    // The pump energy is the summary's, and that is int P_s Q_p dt: the rectangle rule on the
    // supply pressure and pump flow sampled at the start of every interval (an independent
    // sum over the records' states, not the plant's meter) agrees to a few per cent.
    assert_eq!(metrics[4], s.energy.pump_energy_j);
    let h = setup.scenario.control_interval_s;
    let sampled: f64 = run
        .records
        .iter()
        .map(|r| r.supply_pressure * r.pump_flow * h)
        .sum();
    assert!(
        metrics[4] > 1e3 && (metrics[4] - sampled).abs() < 0.03 * sampled,
        "meter {} J, sampled {sampled} J",
        metrics[4]
    );
    Ok(())
}

#[test]
fn outputs_are_bit_identical_for_any_thread_count_and_shards_stack() -> Result {
    let study = small_study()?;
    // r = 2 (10 runs; sigma needs two effects) and 3 Monte Carlo samples.
    let design = StudyDesign::generate(study.space(), MorrisSettings::thesis(2, 5), 3, 6)?;
    let rows = design.inputs.rows();
    assert_eq!(
        (design.morris_rows(), design.monte_carlo_rows()),
        (0..10, 10..13)
    );
    let with_threads = |n: usize| -> Result<Table> {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build()?;
        Ok(pool
            .install(|| study.evaluate_rows(&design.inputs, 0..rows, |_, _| {}))?
            .outputs)
    };
    let one = with_threads(1)?;
    let two = with_threads(2)?;
    let three = with_threads(3)?;
    assert_eq!(bits(&one), bits(&two));
    assert_eq!(bits(&one), bits(&three));
    // Three shards, evaluated on their own, stack to the whole.
    let parts = (0..3)
        .map(|i| {
            let shard = Shard::new(i, 3)?;
            Ok(study
                .evaluate_rows(&design.inputs, shard.rows(rows), |_, _| {})?
                .outputs)
        })
        .collect::<Result<Vec<Table>>>()?;
    assert_eq!(bits(&Table::concat(&parts)?), bits(&one));
    // Every run is a real run: different points, different errors.
    let max_errors: Vec<f64> = (0..rows).map(|r| one.value(r, 0)).collect();
    assert!(max_errors.iter().all(|e| e.is_finite() && *e > 0.0));
    assert!(max_errors.windows(2).any(|w| w[0] != w[1]));
    // And so does the energy (the leakage and the tool's mass change what the pump delivers).
    let energies: Vec<f64> = (0..rows).map(|r| one.value(r, 4)).collect();
    assert_eq!(one.names()[4], "pump_energy");
    assert!(energies.iter().all(|e| e.is_finite() && *e > 0.0));
    assert!(energies.windows(2).any(|w| w[0] != w[1]));
    // The study's lean runs (no records kept) give what the recorded runs give, bit for bit,
    // at every point of the design, safe stops and unfinished runs included.
    let mut stopped = 0;
    for r in 0..rows {
        let full = run_metrics(&study.run(design.inputs.row(r))?);
        let lean: Vec<u64> = (0..5).map(|c| one.value(r, c).to_bits()).collect();
        assert_eq!(lean, full.map(f64::to_bits).to_vec(), "run {r}");
        stopped += usize::from(full[3] > 0.0 || full[2] == 0.0);
    }
    assert!(
        stopped > 0,
        "the design should reach the noise that trips a safe stop"
    );
    // The analysis of the stacked outputs is the analysis of the whole.
    let settings = AnalysisSettings::default();
    assert_eq!(
        analyse(&design, &Table::concat(&parts)?, &settings)?,
        analyse(&design, &one, &settings)?
    );
    Ok(())
}

#[test]
fn bad_problems_are_refused_with_the_parameter_named() -> Result {
    let setup = Setup::load(&scenarios().join("short_square.ron"))?;
    for (parameter, needle) in [
        (
            Parameter::new("tau_v.5", 0.05, 0.2, Scale::Linear),
            "tau_v.5",
        ),
        (
            Parameter::new("tau_v.2", -0.1, 0.2, Scale::Linear),
            "tau_v.2",
        ),
        (Parameter::new("beta", 0.0, 1e9, Scale::Linear), "beta"),
        (
            Parameter::new("length_std", -1.0, 1e-3, Scale::Linear),
            "length_std",
        ),
    ] {
        let space = ParameterSpace::new(vec![parameter])?;
        let e = MachineStudy::new(setup.clone(), space)
            .expect_err(needle)
            .to_string();
        assert!(e.contains(needle) && !e.contains('\n'), "{e}");
    }
    // Sizes are checked before anything is drawn.
    let study = small_study()?;
    let e = StudyDesign::generate(
        study.space(),
        MorrisSettings::thesis(10, 1).with_max_runs(60),
        20,
        2,
    )
    .expect_err("70 runs above 60")
    .to_string();
    assert!(e.contains("60") && e.contains("Monte Carlo 20"), "{e}");
    Ok(())
}
