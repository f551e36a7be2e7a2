//! The plausibility of a machine and its loads at the start pose: a pump that cannot lift the
//! arm it drives, or a payload the machine cannot hold, is refused with one line before a run
//! starts (a run would only show the tool hanging or falling, and call it a result).
//!
//! At rest a cylinder holds its static load F (gravity through the linkage, the tool, a
//! payload; positive pushing on the piston) with its cap side at F / A_C1, or its rod side at
//! -F / A_C2 for a pulling load. To move against the load, the pump must reach that pressure
//! (plus the valve's drop): a pump whose P_s,max is below it cannot lift the arm. A chamber
//! pressure above the port relief's cracking pressure is one the machine cannot hold at all.

use std::path::Path;

use arm_dynamics::Dynamics;
use arm_kinematics::Robot;
use hydro_model::HydraulicParameters;
use nalgebra::Vector4;

use crate::error::{Error, Result};
use crate::fault::{Fault, FaultKind, payload_cylinder_forces};

/// The chamber pressure \[Pa\] that holds the static force `force` \[N\] on cylinder `i`
/// with the other chamber at tank, and whether it is the cap side.
fn holding_pressure(hydraulics: &HydraulicParameters, i: usize, force: f64) -> (f64, bool) {
    let c = &hydraulics.actuators[i].cylinder;
    let tank = hydraulics.pump.tank_pressure;
    if force >= 0.0 {
        (tank + force / c.cap_area, true)
    } else {
        (tank - force / c.rod_side_area, false)
    }
}

/// Refuses a machine (`robot` at `lengths` \[m\], the plant's `hydraulics`, read from the
/// file `hydraulics_file`) whose pump cannot lift the arm from its start pose, and a
/// `ToolLoad` of `faults` whose payload the machine cannot hold there (a holding pressure above
/// the port relief's cracking pressure, or, without relief valves, above the pump's P_s,max).
///
/// # Errors
/// [`Error::Invalid`] naming the hydraulics field or the fault, with the pressure the start
/// pose needs and the cylinder.
pub(crate) fn check(
    robot: &Robot,
    lengths: Vector4<f64>,
    hydraulics: &HydraulicParameters,
    hydraulics_file: &Path,
    faults: &[Fault],
) -> Result<()> {
    let dynamics = Dynamics::new(robot);
    let gravity_forces = dynamics.gravity_cylinder_forces(&lengths)?;
    let pump_max = hydraulics.pump.max_supply_pressure;
    let bar = |p: f64| p / 1e5;
    for i in 0..4 {
        let (p, cap) = holding_pressure(hydraulics, i, gravity_forces[i]);
        if p > pump_max {
            return Err(Error::invalid(
                format!(
                    "pump.max_supply_pressure (of {})",
                    hydraulics_file.display()
                ),
                pump_max,
                format!(
                    "a pump that can lift the arm: at the start pose cylinder {} holds it with its {} side at {:.0} bar, above the pump's {:.0} bar",
                    i + 1,
                    if cap { "cap" } else { "rod" },
                    bar(p),
                    bar(pump_max)
                ),
            ));
        }
    }
    let jacobian = robot.evaluate(&lengths)?.cylinder_jacobian;
    for (n, fault) in faults.iter().enumerate() {
        let FaultKind::ToolLoad { mass_kg } = fault.kind else {
            continue;
        };
        let forces: Vector4<f64> =
            gravity_forces + payload_cylinder_forces(&jacobian, mass_kg, robot.gravity());
        for i in 0..4 {
            let (p, cap) = holding_pressure(hydraulics, i, forces[i]);
            let relief = hydraulics.actuators[i]
                .port_valves
                .relief
                .as_ref()
                .map(|r| (r.cracking_pressure, "its port relief's"));
            let (limit, what) = relief.unwrap_or((pump_max, "the pump's"));
            if p > limit {
                return Err(Error::invalid(
                    format!("faults[{n}].kind.ToolLoad.mass_kg"),
                    mass_kg,
                    format!(
                        "a payload the machine can hold: at the start pose cylinder {} would hold it with its {} side at {:.0} bar, above {what} {:.0} bar",
                        i + 1,
                        if cap { "cap" } else { "rod" },
                        bar(p),
                        bar(limit)
                    ),
                ));
            }
        }
    }
    Ok(())
}
