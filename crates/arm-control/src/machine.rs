//! What the controller knows of the machine: the cylinder strokes (from the robot), and per
//! actuator the first-order model of eq 3.26 and the valve-flow limits (from the nominal
//! hydraulic parameters).

use arm_kinematics::Robot;
use hydro_model::{FirstOrderModel, HydraulicParameters};
use ik_qp::CylinderAreas;
use nalgebra::Vector4;

use crate::config::MpcSettings;
use crate::error::{Error, Result};

/// Number of cylinders of the arm.
pub(crate) const N: usize = 4;

/// Largest flow reference of a valve fully open at the nominal margin \[m^3/s\]:
/// c_d w_a x_v,max sqrt(2 dP_LS / rho) (the orifice of eq 3.7 at the pump's design drop).
pub fn valve_capacity(params: &HydraulicParameters, actuator: usize) -> f64 {
    let v = &params.actuators[actuator].valve;
    v.discharge_coefficient
        * v.area_gradient
        * v.max_opening
        * (2.0 * params.pump.margin_pressure / params.fluid.density).sqrt()
}

/// The controller's model of the machine (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct MachineModel {
    /// The first-order model of each cylinder and its valve (eq 3.26).
    pub models: [FirstOrderModel; N],
    /// Piston areas by direction (A_C1 extending, A_C2 retracting).
    pub areas: CylinderAreas,
    /// L_min of each cylinder \[m\].
    pub stroke_min: Vector4<f64>,
    /// L_max of each cylinder \[m\].
    pub stroke_max: Vector4<f64>,
    /// Lowest flow reference of each valve (retracting) \[m^3/s\].
    pub flow_lower: [f64; N],
    /// Highest flow reference of each valve (extending) \[m^3/s\].
    pub flow_upper: [f64; N],
    /// The pump's nominal load-sensing margin dP_LS \[Pa\].
    pub margin_pressure: f64,
    /// Each valve's orifice gain c_d w_a sqrt(2 / rho) \[m^2 / (m sqrt(Pa))\]: flow per metre
    /// of spool opening per square root of the pressure drop (eqs 3.6-3.9), what its
    /// feed-forward believes in.
    pub valve_gains: [f64; N],
    /// Each valve's largest spool opening x_v,max \[m\].
    pub max_openings: [f64; N],
    /// The highest pressure the hydraulics can hold \[Pa\]: the pump's P_s,max, or a port
    /// relief's full-flow pressure where one is fitted higher.
    pub pressure_max: f64,
    /// Each cylinder's nominal friction (F_c \[N\], c_v \[N s/m\], k_tanh \[s/m\]): the force
    /// F_c tanh(k_tanh L_dot) + c_v L_dot the tool-mass estimator takes off the measured force.
    pub friction: [[f64; 3]; N],
}

impl MachineModel {
    /// The model of a machine whose arm is `robot` and whose hydraulics are `hydraulics` (four
    /// actuators whose strokes equal the robot's L_max - L_min), with the valve limits of `mpc`.
    ///
    /// # Errors
    /// [`Error::Machine`] when the robot and the hydraulics disagree; [`Error::Hydraulics`] for
    /// unusable parameters.
    pub fn new(robot: &Robot, hydraulics: &HydraulicParameters, mpc: &MpcSettings) -> Result<Self> {
        hydraulics.validate()?;
        if hydraulics.actuators.len() != N {
            return Err(Error::Machine(format!(
                "the arm has 4 cylinders, the hydraulics describe {}",
                hydraulics.actuators.len()
            )));
        }
        let (stroke_min, stroke_max) = (robot.cylinder_min(), robot.cylinder_max());
        for (i, a) in hydraulics.actuators.iter().enumerate() {
            let stroke = stroke_max[i] - stroke_min[i];
            if (a.cylinder.stroke - stroke).abs() > 1e-9 {
                return Err(Error::Machine(format!(
                    "actuators[{i}].cylinder.stroke = {} m, but the robot's cylinder {} has L_max - L_min = {stroke} m",
                    a.cylinder.stroke,
                    i + 1
                )));
            }
        }
        let models: [FirstOrderModel; N] =
            std::array::from_fn(|i| FirstOrderModel::from_actuator(&hydraulics.actuators[i]));
        let areas = CylinderAreas::new(
            Vector4::from_fn(|i, _| models[i].cap_area),
            Vector4::from_fn(|i, _| models[i].cap_area * models[i].area_ratio),
        )?;
        let mut flow_lower = [0.0; N];
        let mut flow_upper = [0.0; N];
        for i in 0..N {
            let capacity = mpc
                .valve_flow_limit
                .unwrap_or_else(|| valve_capacity(hydraulics, i));
            // Retracting, the valve meters the rod side through an A_r times smaller opening
            // (eq 3.10), so the largest retracting flow is A_r times the extending one.
            flow_lower[i] = -models[i].area_ratio * capacity;
            flow_upper[i] = capacity;
        }
        let root = (2.0 / hydraulics.fluid.density).sqrt();
        let valve_gains = std::array::from_fn(|i| {
            let v = &hydraulics.actuators[i].valve;
            v.discharge_coefficient * v.area_gradient * root
        });
        let max_openings = std::array::from_fn(|i| hydraulics.actuators[i].valve.max_opening);
        Ok(Self {
            models,
            areas,
            stroke_min,
            stroke_max,
            flow_lower,
            flow_upper,
            margin_pressure: hydraulics.pump.margin_pressure,
            valve_gains,
            max_openings,
            pressure_max: hydraulics
                .actuators
                .iter()
                .filter_map(|a| a.port_valves.relief.as_ref())
                .map(|r| r.cracking_pressure + r.pressure_override)
                .fold(hydraulics.pump.max_supply_pressure, f64::max),
            friction: std::array::from_fn(|i| {
                let c = &hydraulics.actuators[i].cylinder;
                [c.coulomb_friction, c.viscous_damping, c.friction_smoothing]
            }),
        })
    }
}
