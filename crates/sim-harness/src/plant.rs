//! The simulated machine: what a controller on a real arm would be connected to. One type,
//! [`SimulatedMachine`], holds the nonlinear hydraulic plant (`hydro-model`'s [`Simulator`], four
//! cylinders on one load-sensing pump, flow-controlled valves), the arm's loads on the rods
//! (`arm-dynamics`: gravity, or the full cylinder-space dynamics of eq 3.55), the sensors
//! ([`Sensors`]: length transducers, the pressure transducers of the valves' feed-forward and
//! of the machine controller) and the fault injector ([`FaultInjector`]). Per control interval
//! the loop calls, in this order: [`SimulatedMachine::begin_step`] (plant faults, the true
//! state), [`SimulatedMachine::observe`] (what the sensors deliver), [`SimulatedMachine::apply`]
//! (the valve command and the loads, held over the interval) and
//! [`SimulatedMachine::advance`].
//!
//! Noise streams (seeded ChaCha8, reproducible): the length transducers and the valves' own
//! pressure transducers share the scenario's seed, drawn in that order each interval (four
//! lengths, then the supply and the eight chamber readings of the valves' feed-forward when the
//! pressure noise is on); the machine controller's supply and load-sense transducers have a
//! stream of their own (seed ^ 0x5AFE...), and the excess-noise fault another
//! ([`FaultInjector`]).

use arm_control::{Measurement, OperatorCommand};
use arm_dynamics::Dynamics;
use arm_kinematics::Robot;
use hydro_model::{
    Energies, EnergyMeter, HydraulicParameters, Preload, PressureSensorOffsets, Simulator,
    SolverSettings, ValveControl,
};
use nalgebra::{Matrix3x4, Vector3, Vector4};

use crate::error::Result;
use crate::fault::{FaultInjector, PressureReadings};
use crate::scenario::{ExternalForceModel, PlantStart, Setup};
use crate::sensors::{SensorNoise, Sensors};

/// Number of cylinders of the arm.
const N: usize = 4;

/// The true state of the machine at the start of an interval (SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Cylinder lengths \[m\].
    pub lengths: Vector4<f64>,
    /// Cylinder velocities \[m/s\].
    pub velocities: Vector4<f64>,
    /// Valve flows (positive into the cap side) \[m^3/s\].
    pub valve_flows: Vector4<f64>,
    /// Spool positions x_v \[m\].
    pub spool_positions: Vector4<f64>,
    /// Cap-side chamber pressures P_C1 \[Pa\].
    pub cap_pressures: Vector4<f64>,
    /// Rod-side chamber pressures P_C2 \[Pa\].
    pub rod_pressures: Vector4<f64>,
    /// Supply pressure P_s \[Pa\].
    pub supply_pressure: f64,
    /// Load-sense pressure P_LS \[Pa\].
    pub load_sense_pressure: f64,
    /// Pump flow Q_p \[m^3/s\].
    pub pump_flow: f64,
    /// The tool's pose (x, z, pitch) \[m, m, rad\].
    pub pose: Vector3<f64>,
    /// The tool's task velocity J_bar L_dot \[m/s, m/s, rad/s\].
    pub task_velocity: Vector3<f64>,
    /// J_bar = d(x, z, pitch)/dL at the true lengths.
    pub cylinder_jacobian: Matrix3x4<f64>,
    /// Whether a port relief valve of any cylinder is passing flow (a chamber above its
    /// setting).
    pub relieving: bool,
    /// Whether a chamber of any cylinder is at the cavitation floor (hydro-model's
    /// `CylinderOutputs::cavitating`).
    pub cavitating: bool,
}

/// The hydraulics of `setup`'s plant as the machine runs them: its valves flow controlled.
pub fn plant_hydraulics(setup: &Setup) -> HydraulicParameters {
    let mut params = setup.plant_hydraulics.clone();
    for a in &mut params.actuators {
        a.valve.control = ValveControl::Flow;
    }
    params
}

/// The plant `params` (from [`plant_hydraulics`]) at rest at `setup`'s initial lengths under
/// the cylinder `forces` \[N\], its chambers sharing them as the scenario's [`PlantStart`]
/// says, integrated with `settings`: the plant [`SimulatedMachine::new`] starts, for a caller
/// that drives it without the machine around it.
///
/// # Errors
/// Parameters or forces the simulator rejects, or a load the plant cannot hold at rest.
pub fn start_plant(
    setup: &Setup,
    params: HydraulicParameters,
    forces: &[f64],
    settings: SolverSettings,
) -> Result<Simulator> {
    let l_min = setup.robot.cylinder_min();
    let positions: Vec<f64> = (0..N)
        .map(|i| setup.initial_lengths[i] - l_min[i])
        .collect();
    Ok(match setup.scenario.plant_start {
        PlantStart::Equilibrium => {
            let pressure = params.pump.tank_pressure;
            Simulator::at_equilibrium(
                params,
                &positions,
                forces,
                Preload::LowSide { pressure },
                settings,
            )?
        }
        PlantStart::EqualPressures => Simulator::at_rest(params, &positions, forces, settings)?,
    })
}

/// The plant, its loads, sensors and faults behind one type (see the module docs).
#[derive(Debug)]
pub struct SimulatedMachine {
    plant: Simulator,
    robot: Robot,
    dynamics: Dynamics,
    external_force: ExternalForceModel,
    l_min: Vector4<f64>,
    sensors: Sensors,
    controller_pressure_sensors: Sensors,
    /// The second channel of the length measurement, where fitted.
    second_length_channel: Option<Sensors>,
    /// The valves' spool-position feedback, where fitted (its noise generator).
    spool_feedback: Option<Sensors>,
    pressure_offsets: [PressureSensorOffsets; N],
    injector: FaultInjector,
    /// Whether a fault of the run touches a pressure transducer.
    pressure_faults: bool,
    lengths: Vector4<f64>,
    forces: Vector4<f64>,
    solver_limits: Option<(Option<f64>, Option<u32>)>,
    meter: EnergyMeter,
    interval_energy: Energies,
    tool_load: f64,
}

impl SimulatedMachine {
    /// The machine of `setup`, at rest at its initial lengths, its valves flow controlled. The
    /// loads at rest are gravity through the linkage (arm and tool) and any payload a fault puts
    /// on the tool from the first interval; how the chambers share them is the scenario's
    /// [`PlantStart`]: by default the static equilibrium a closed-centre valve leaves
    /// ([`Simulator::at_equilibrium`] with [`Preload::LowSide`] at the tank pressure, the pump at
    /// stand-by), or both chambers at the same pressure (the thesis's start).
    ///
    /// # Errors
    /// Plant parameters, faults or sensor settings the simulator rejects, or a load the machine
    /// cannot hold at rest (its holding pressure opens a port relief valve).
    pub fn new(setup: &Setup) -> Result<Self> {
        let scenario = &setup.scenario;
        let robot = setup.robot.clone();
        let plant_params = plant_hydraulics(setup);
        let dynamics = Dynamics::new(&robot);
        let l_min = robot.cylinder_min();
        let lengths = setup.initial_lengths;
        let injector = FaultInjector::new(
            &scenario.faults,
            &scenario.sensors,
            scenario.control_interval_s,
            &plant_params,
            l_min,
        )?;
        let jacobian = robot.evaluate(&lengths)?.cylinder_jacobian;
        let forces = dynamics.gravity_cylinder_forces(&lengths)?
            + injector.extra_forces(0, &jacobian, robot.gravity());
        let plant = start_plant(
            setup,
            plant_params,
            forces.as_slice(),
            scenario.plant_solver,
        )?;
        let sensors = Sensors::new(&scenario.sensors)?;
        let controller_pressure_sensors = Sensors::new(&SensorNoise {
            seed: scenario.sensors.seed ^ 0x5AFE_5AFE_5AFE_5AFE,
            ..scenario.sensors.clone()
        })?;
        let second_length_channel = if scenario.sensors.redundant_lengths {
            Some(Sensors::new(&SensorNoise {
                seed: scenario.sensors.seed ^ 0x2C4A_11E1_D0C5_0002,
                ..scenario.sensors.clone()
            })?)
        } else {
            None
        };
        let spool_feedback = if scenario.sensors.spool_positions {
            Some(Sensors::new(&SensorNoise {
                length_std_m: crate::sensors::SPOOL_FEEDBACK_STD_M,
                pressure_std_pa: 0.0,
                seed: scenario.sensors.seed ^ 0x5900_1FEE_DBAC_0003,
                redundant_lengths: false,
                spool_positions: false,
            })?)
        } else {
            None
        };
        let meter = EnergyMeter::new(&plant);
        Ok(Self {
            plant,
            robot,
            dynamics,
            external_force: scenario.external_force,
            l_min,
            sensors,
            controller_pressure_sensors,
            second_length_channel,
            spool_feedback,
            pressure_offsets: [PressureSensorOffsets::default(); N],
            pressure_faults: injector.has_pressure_faults(),
            injector,
            lengths,
            forces,
            solver_limits: None,
            meter,
            interval_energy: Energies::default(),
            tool_load: 0.0,
        })
    }

    /// The lengths the sensors deliver at the start, before the first interval (noise, no
    /// faults): what a controller starts from.
    pub fn first_measurement(&mut self) -> Measurement {
        Measurement::lengths(self.sensors.measure_lengths(&self.lengths).into())
    }

    /// The arm's kinematics.
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Injects `fault` from now on (a live session's fault button): its window is taken at the
    /// control interval of the run, exactly as if the scenario had listed it after its own
    /// faults, so that a recorded session replays it identically.
    ///
    /// # Errors
    /// A fault whose values are invalid (the field named).
    pub fn inject(&mut self, fault: &crate::fault::Fault) -> Result<()> {
        self.injector.push(fault)?;
        self.pressure_faults = self.injector.has_pressure_faults();
        Ok(())
    }

    /// Hangs a payload of `mass_kg` \[kg\] on the tool point from the next [`Self::apply`] on,
    /// in place of the previous one (zero: none, the start): its weight adds
    /// F = J_bar^T (0, m g, 0) to the cylinder forces, as a `ToolLoad` fault does (the machine
    /// FMU's tool-load input).
    ///
    /// # Errors
    /// A mass that is negative or not finite, named.
    pub fn set_tool_load(&mut self, mass_kg: f64) -> Result<()> {
        if !(mass_kg.is_finite() && mass_kg >= 0.0) {
            return Err(crate::error::Error::invalid(
                "tool_load",
                mass_kg,
                "a finite mass >= 0 kg",
            ));
        }
        self.tool_load = mass_kg;
        Ok(())
    }

    /// The plant.
    pub fn plant(&self) -> &Simulator {
        &self.plant
    }

    /// The plant's outputs at its current state (every cylinder's positions, pressures, spool
    /// and flows; the pump's): what a test of the plant's faults reads.
    pub fn plant_outputs(
        &mut self,
    ) -> (Vec<hydro_model::CylinderOutputs>, hydro_model::PumpOutputs) {
        let (cylinders, pump) = self.plant.outputs();
        (cylinders.to_vec(), *pump)
    }

    /// Starts interval `k`: the plant faults of the interval, and the true state at its start.
    ///
    /// # Errors
    /// The plant's rejection of a fault's parameters, or kinematics outside the linkage domain.
    pub fn begin_step(&mut self, k: usize) -> Result<Truth> {
        self.injector.apply_plant(k, &mut self.plant)?;
        let (cylinders, pump) = self.plant.outputs();
        let velocities = Vector4::from_fn(|i, _| cylinders[i].velocity);
        self.lengths = Vector4::from_fn(|i, _| self.l_min[i] + cylinders[i].position);
        let state = self.robot.evaluate(&self.lengths)?;
        Ok(Truth {
            lengths: self.lengths,
            velocities,
            valve_flows: Vector4::from_fn(|i, _| cylinders[i].valve_flow),
            spool_positions: Vector4::from_fn(|i, _| cylinders[i].spool_position),
            cap_pressures: Vector4::from_fn(|i, _| cylinders[i].cap_pressure),
            rod_pressures: Vector4::from_fn(|i, _| cylinders[i].rod_pressure),
            supply_pressure: pump.supply_pressure,
            load_sense_pressure: pump.load_sense_pressure,
            pump_flow: pump.pump_flow,
            pose: state.pose,
            task_velocity: state.cylinder_jacobian * velocities,
            cylinder_jacobian: state.cylinder_jacobian,
            relieving: cylinders.iter().any(|c| c.relieving()),
            cavitating: cylinders.iter().any(|c| c.cavitating()),
        })
    }

    /// The solver limits (`time_limit_s`, `max_iterations`) to set from interval `k` on, when
    /// they change: a fault's, or `(None, None)` (the controller's own) when it ends.
    pub fn solver_limits_change(&mut self, k: usize) -> Option<(Option<f64>, Option<u32>)> {
        let limits = self.injector.solver_limits(k);
        (limits != self.solver_limits).then(|| {
            self.solver_limits = limits;
            limits.unwrap_or((None, None))
        })
    }

    /// What the sensors deliver at the start of interval `k`, with the injected sensor faults:
    /// the lengths; the chamber pressures as the valves' transducers read them (their readings
    /// also enter the valves' feed-forward over the interval); supply and load-sense pressure
    /// from the machine controller's own transducers.
    pub fn observe(&mut self, k: usize, truth: &Truth) -> Measurement {
        let mut lengths = self.sensors.measure_lengths(&truth.lengths);
        self.injector.corrupt_lengths(k, &mut lengths);
        // The second channel, where fitted: its own noise, none of the first channel's faults.
        let redundant_lengths = self
            .second_length_channel
            .as_mut()
            .map(|channel| channel.measure_lengths(&truth.lengths).into());
        // The valves' pressure transducers: one supply-pressure sensor serves all four.
        if self.sensors.measures_pressure() {
            let supply = self.sensors.pressure_noise();
            for offset in &mut self.pressure_offsets {
                *offset = PressureSensorOffsets {
                    supply_pressure: supply,
                    cap_pressure: self.sensors.pressure_noise(),
                    rod_pressure: self.sensors.pressure_noise(),
                };
            }
        } else if self.pressure_faults {
            // The readings a fault edited last interval are not this interval's noise.
            self.pressure_offsets = [PressureSensorOffsets::default(); N];
        }
        let supply = self
            .controller_pressure_sensors
            .measure_pressure(truth.supply_pressure);
        let load_sense = self
            .controller_pressure_sensors
            .measure_pressure(truth.load_sense_pressure);
        let offsets = &self.pressure_offsets;
        let transducers = PressureReadings {
            cap: std::array::from_fn(|i| truth.cap_pressures[i] + offsets[i].cap_pressure),
            rod: std::array::from_fn(|i| truth.rod_pressures[i] + offsets[i].rod_pressure),
            valve_supply: truth.supply_pressure + offsets[0].supply_pressure,
            supply,
            load_sense,
        };
        let read = if self.pressure_faults {
            let (valve, controller) = self.injector.corrupt_pressures(k, &transducers);
            // The valves' feed-forward reads what their transducers read, faults included.
            for (i, offset) in self.pressure_offsets.iter_mut().enumerate() {
                *offset = PressureSensorOffsets {
                    supply_pressure: valve.valve_supply - truth.supply_pressure,
                    cap_pressure: valve.cap[i] - truth.cap_pressures[i],
                    rod_pressure: valve.rod[i] - truth.rod_pressures[i],
                };
            }
            controller
        } else {
            transducers
        };
        Measurement {
            lengths: lengths.into(),
            cap_pressures: read.cap.map(Some),
            rod_pressures: read.rod.map(Some),
            supply_pressure: Some(read.supply),
            load_sense_pressure: Some(read.load_sense),
            redundant_lengths,
            spool_positions: self
                .spool_feedback
                .as_mut()
                .map(|feedback| feedback.measure_lengths(&truth.spool_positions).into()),
        }
    }

    /// The command that reaches the controller in interval `k` from the scripted operator's
    /// `command`: the remote reads it on both tracks of its sticks and sends it as telegram
    /// `k`, and the injected faults corrupt the value or the link.
    pub fn operator_command(&mut self, k: usize, command: Vector3<f64>) -> OperatorCommand {
        self.injector.operator_command(k, command, k as u64)
    }

    /// Whether an injected fault is active in interval `k` (for the records only).
    pub fn fault_active(&self, k: usize) -> bool {
        self.injector.any_active(k)
    }

    /// The payload on the tool point at step `k` \[kg\]: [`SimulatedMachine::set_tool_load`]
    /// plus the active `ToolLoad` faults (the truth a tool-mass estimate is scored against; the
    /// controller never sees it). Read as the injector's payload force on a unit regressor:
    /// J_bar with dz/dL_1 = 1 and g = 1 turn the force on cylinder 1 into the mass.
    pub fn payload_kg(&self, k: usize) -> f64 {
        let mut unit = nalgebra::Matrix3x4::zeros();
        unit[(1, 0)] = 1.0;
        self.tool_load + self.injector.extra_forces(k, &unit, 1.0)[0]
    }

    /// Closes (`true`) or opens the machine's work-line lock valves, where its hydraulics fit
    /// them (`actuators[i].lock_valves`), from the next interval on: the controller's
    /// [`arm_control::ValveCommand::lock_work_lines`].
    pub fn set_work_lines_locked(&mut self, locked: bool) {
        self.plant.set_work_lines_locked(locked);
    }

    /// Holds the valve command `flows` \[m^3/s\] and the loads on the rods over interval `k`: the
    /// cylinder forces at the true state (gravity, or eq 3.55 with the arm's reflected inertia as
    /// a rigid load inside the plant), an injected payload, and the valves' pressure-reading
    /// offsets. Returns the external cylinder forces applied \[N\].
    ///
    /// # Errors
    /// Dynamics outside the linkage domain, or inputs the plant rejects.
    pub fn apply(&mut self, k: usize, truth: &Truth, flows: &[f64; N]) -> Result<Vector4<f64>> {
        self.forces = match self.external_force {
            ExternalForceModel::Gravity => self.dynamics.gravity_cylinder_forces(&truth.lengths)?,
            ExternalForceModel::FullDynamics => {
                // The arm's reflected inertia rides on the rods as a rigid load inside the
                // plant's ODE (held over the interval); only C~ L' + g~ is an external force.
                let cylinder = self
                    .dynamics
                    .cylinder_space(&truth.lengths, &truth.velocities)?;
                self.plant.set_load_mass(cylinder.mass.as_slice())?;
                cylinder.coriolis * truth.velocities + cylinder.gravity
            }
        };
        if self.sensors.measures_pressure() || self.pressure_faults {
            self.plant.set_pressure_offsets(&self.pressure_offsets)?;
        }
        self.forces +=
            self.injector
                .extra_forces(k, &truth.cylinder_jacobian, self.robot.gravity());
        if self.tool_load != 0.0 {
            self.forces += crate::fault::payload_cylinder_forces(
                &truth.cylinder_jacobian,
                self.tool_load,
                self.robot.gravity(),
            );
        }
        // A valve with its polarity reversed receives the negated reference.
        let received = self.injector.valve_commands(k, flows);
        self.plant.set_inputs(&received, self.forces.as_slice())?;
        Ok(self.forces)
    }

    /// Integrates the plant over `h` \[s\] with the inputs held, metering its hydraulic
    /// energy over the integrator's accepted steps ([`EnergyMeter`]; the trajectory is that of
    /// [`Simulator::advance`]).
    ///
    /// # Errors
    /// [`hydro_model::Error::Integration`] when the integrator fails.
    pub fn advance(&mut self, h: f64) -> Result<()> {
        self.interval_energy = Energies::default();
        self.interval_energy = self.meter.advance(&mut self.plant, h)?;
        Ok(())
    }

    /// The hydraulic energies of the last interval [`Self::advance`] integrated \[J\] (zero
    /// before the first, and after a failed integration).
    pub fn interval_energy(&self) -> Energies {
        self.interval_energy
    }
}
