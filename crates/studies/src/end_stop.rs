//! The end-stop guard's figure (`docs/faults.md`, "End stops"): the operator drives out of reach
//! at 0.5 m/s from the equilibrium start (`scenarios/end_stop/out_of_reach.ron`), once with the
//! guard's valve model alone (`supervisor.end_stop_meter_out = false`) and once with its
//! meter-out gain; cylinder 3's approach to its lower end, interval by interval.

use serde::Serialize;
use sim_harness::closed_loop;
use sim_harness::scenario::Setup;

use crate::Result;

/// The study's scenario (relative to the workspace root).
pub const DEFAULT_SCENARIO: &str = "scenarios/end_stop/out_of_reach.ron";

/// Cylinder 3 (index 2), the one driven against its lower end.
pub const CYLINDER: usize = 2;

/// The two guards compared: (name, `supervisor.end_stop_meter_out`).
pub const GUARDS: [(&str, bool); 2] = [("model only", false), ("meter-out gain", true)];

/// Cylinder 3 at one control interval (SI units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// Time \[s\].
    pub time_s: f64,
    /// True length above its lower end \[m\] (negative: inside the end stop).
    pub distance_to_lower_end_m: f64,
    /// Piston velocity \[m/s\].
    pub velocity_m_s: f64,
    /// Flow reference sent to its valve \[m^3/s\].
    pub flow_reference_m3_s: f64,
    /// Cap-side pressure \[Pa\].
    pub cap_pressure_pa: f64,
    /// Rod-side pressure \[Pa\].
    pub rod_pressure_pa: f64,
    /// Supply pressure \[Pa\].
    pub supply_pressure_pa: f64,
}

/// One guard's run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuardRun {
    /// The guard's name (one of [`GUARDS`]).
    pub guard: &'static str,
    /// How far cylinder 3 went into its lower end stop at most \[m\] (0: never).
    pub depth_m: f64,
    /// Cylinder 3 at every control interval.
    pub samples: Vec<Sample>,
}

/// Runs `setup` once per guard of [`GUARDS`].
///
/// # Errors
/// A run that fails.
pub fn run(setup: &Setup) -> Result<Vec<GuardRun>> {
    let l_min = setup.robot.cylinder_min()[CYLINDER];
    let mut runs = Vec::with_capacity(GUARDS.len());
    for (guard, meter_out) in GUARDS {
        let mut s = setup.clone();
        s.scenario.supervisor.end_stop_meter_out = meter_out;
        let result = closed_loop::run(&s, &mut |_| {})?;
        let depth_m = result
            .records
            .iter()
            .map(|r| l_min - r.lengths[CYLINDER])
            .fold(0.0, f64::max);
        let samples = result
            .records
            .iter()
            .map(|r| Sample {
                time_s: r.time,
                distance_to_lower_end_m: r.lengths[CYLINDER] - l_min,
                velocity_m_s: r.velocities[CYLINDER],
                flow_reference_m3_s: r.flow_references[CYLINDER],
                cap_pressure_pa: r.cap_pressures[CYLINDER],
                rod_pressure_pa: r.rod_pressures[CYLINDER],
                supply_pressure_pa: r.supply_pressure,
            })
            .collect();
        runs.push(GuardRun {
            guard,
            depth_m,
            samples,
        });
    }
    Ok(runs)
}
