//! `CartesianController` and `SimulatedMachine`: `arm-control`'s controller and `sim-harness`'s
//! simulated machine, each built from a scenario file (which names the robot and hydraulics
//! files), so that a control loop can be written in Python.

use std::path::PathBuf;

use arm_control::supervisor::{Event, Mode};
use arm_control::{Controller, Measurement, OperatorCommand, SelectedController, StepReport};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim_harness::mpc_core::nalgebra::{Vector3, Vector4};
use sim_harness::operator::Operator;
use sim_harness::plant::{SimulatedMachine, Truth};
use sim_harness::scenario::Setup;

use crate::args::{array, bad, existing_file, fixed, number, rust_error, shape_text, vec1};

/// Loads a scenario and the files it names.
fn setup(scenario: PathBuf) -> PyResult<Setup> {
    let path = existing_file("scenario", &scenario)?;
    Setup::load(&path).map_err(rust_error)
}

/// Four values, NaN allowed (the supervisor's to handle), shape checked.
fn four(name: &str, value: &Bound<'_, PyAny>) -> PyResult<[f64; 4]> {
    let a = array(name, value)?;
    if a.shape != [4] {
        return Err(bad(
            name,
            format!("expected shape (4,), got {}", shape_text(&a.shape)),
        ));
    }
    Ok([a.data[0], a.data[1], a.data[2], a.data[3]])
}

/// A measurement: an array of four lengths, or a dict as `SimulatedMachine.measure()` returns
/// (`lengths`, optional `cap_pressures`, `rod_pressures`, `supply_pressure`,
/// `load_sense_pressure`).
fn measurement(value: &Bound<'_, PyAny>) -> PyResult<Measurement> {
    let Ok(dict) = value.cast::<PyDict>() else {
        return Ok(Measurement::lengths(four("measurement", value)?));
    };
    let item = |key: &str| -> PyResult<Option<Bound<'_, PyAny>>> {
        Ok(dict.get_item(key)?.filter(|v| !v.is_none()))
    };
    let lengths =
        item("lengths")?.ok_or_else(|| bad("measurement", "the dict has no 'lengths'"))?;
    let mut m = Measurement::lengths(four("measurement['lengths']", &lengths)?);
    if let Some(p) = item("cap_pressures")? {
        m.cap_pressures = four("measurement['cap_pressures']", &p)?.map(Some);
    }
    if let Some(p) = item("rod_pressures")? {
        m.rod_pressures = four("measurement['rod_pressures']", &p)?.map(Some);
    }
    if let Some(p) = item("supply_pressure")? {
        m.supply_pressure = Some(
            p.extract::<f64>()
                .map_err(|_| bad("measurement['supply_pressure']", "expected a number"))?,
        );
    }
    if let Some(p) = item("load_sense_pressure")? {
        m.load_sense_pressure = Some(
            p.extract::<f64>()
                .map_err(|_| bad("measurement['load_sense_pressure']", "expected a number"))?,
        );
    }
    Ok(m)
}

fn measurement_dict<'py>(py: Python<'py>, m: &Measurement) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("lengths", vec1(py, m.lengths.to_vec()))?;
    let pressures = |p: &[Option<f64>; 4]| -> Option<Vec<f64>> { p.iter().copied().collect() };
    d.set_item(
        "cap_pressures",
        pressures(&m.cap_pressures).map(|p| vec1(py, p)),
    )?;
    d.set_item(
        "rod_pressures",
        pressures(&m.rod_pressures).map(|p| vec1(py, p)),
    )?;
    d.set_item("supply_pressure", m.supply_pressure)?;
    d.set_item("load_sense_pressure", m.load_sense_pressure)?;
    Ok(d)
}

fn event_dict<'py>(py: Python<'py>, e: &Event) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("time_s", e.time_s)?;
    d.set_item("kind", format!("{:?}", e.kind))?;
    d.set_item("cylinder", e.cylinder)?;
    d.set_item("message", e.to_string())?;
    Ok(d)
}

fn report_dict<'py>(py: Python<'py>, r: &StepReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("time_s", r.time_s)?;
    d.set_item("resumed", r.resumed)?;
    for (key, v) in [
        ("estimated_lengths", r.estimated_lengths),
        ("estimated_velocities", r.estimated_velocities),
        ("estimated_flows", r.estimated_flows),
        ("velocity_reference", r.velocity_reference),
        ("flow_targets", r.flow_targets),
        ("flow_references", r.flow_references),
        ("flow_ratio", r.supervisor.flow_ratio),
        ("innovation_rms", r.supervisor.innovation_rms),
    ] {
        d.set_item(key, vec1(py, v.to_vec()))?;
    }
    for (key, v) in [
        ("operator_command", r.operator_command),
        ("accepted_command", r.accepted_command),
        ("controller_reference", r.supervisor.controller_reference),
    ] {
        d.set_item(key, vec1(py, v.to_vec()))?;
    }
    d.set_item("ik_solved", r.ik_solved)?;
    d.set_item("ik_relaxed", r.ik_relaxed)?;
    d.set_item("mpc_solved", r.mpc_solved)?;
    d.set_item("mpc_slack", r.mpc_slack)?;
    d.set_item("safe_stop", r.supervisor.mode == Mode::SafeStop)?;
    d.set_item("fallback", r.supervisor.fallback)?;
    d.set_item("rejected", r.supervisor.rejected.to_vec())?;
    d.set_item("supply_margin_pa", r.supervisor.supply_margin_pa)?;
    d.set_item(
        "held",
        r.supervisor
            .held
            .iter()
            .map(|k| format!("{k:?}"))
            .collect::<Vec<_>>(),
    )?;
    d.set_item("ik_us", r.ik_us)?;
    d.set_item("mpc_us", r.mpc_us)?;
    Ok(d)
}

/// The cartesian controller of a scenario: the one its `controller` field names, the cascade of
/// thesis section 3.5 (supervisor, estimator, CLIK-QP, MPC: arm-control's
/// `CartesianController`, the default) or the unified task-space MPC (supervisor,
/// estimator, one MPC: arm-control's `UnifiedController`); `kind` says which.
///
/// CartesianController(scenario): the controller a scenario file (RON, e.g.
/// scenarios/square/noise.ron, scenarios/square/unified.ron) configures, for the robot and
/// nominal hydraulics it names. Start it with reset(measurement), then call
/// step(t, measurement, command) once per control interval.
#[pyclass(
    name = "CartesianController",
    module = "hydraulic_arm_control",
    unsendable
)]
pub struct PyController {
    controller: SelectedController,
    interval: f64,
}

#[pymethods]
impl PyController {
    #[new]
    fn new(scenario: PathBuf) -> PyResult<Self> {
        let setup = setup(scenario)?;
        let controller = SelectedController::new(
            setup.scenario.controller_config(),
            &setup.scenario.controller,
            &setup.robot,
            &setup.nominal_hydraulics,
        )
        .map_err(rust_error)?;
        Ok(Self {
            controller,
            interval: setup.scenario.control_interval_s,
        })
    }

    /// The control interval h [s].
    #[getter]
    fn control_interval(&self) -> f64 {
        self.interval
    }

    /// Which controller the scenario named: 'cascade' (CLIK-QP + MPC) or 'unified' (the
    /// unified task-space MPC).
    #[getter]
    fn kind(&self) -> &'static str {
        self.controller.name()
    }

    /// reset(measurement, ik_lengths=None): starts (again) at the measured state of a machine
    /// at rest. `measurement`: four cylinder lengths [m] or a dict as SimulatedMachine.measure()
    /// returns. `ik_lengths` (4,): start the IK's references there instead of at the measured
    /// lengths (a simulation that knows the true start state; see
    /// SimulatedMachine.initial_lengths).
    #[pyo3(signature = (measurement, ik_lengths=None))]
    fn reset(
        &mut self,
        measurement: &Bound<'_, PyAny>,
        ik_lengths: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let m = self::measurement(measurement)?;
        match ik_lengths {
            None => self.controller.reset(&m),
            Some(l) => {
                let l = fixed::<4>("ik_lengths", l)?;
                self.controller.reset_at(&m, &Vector4::from(l))
            }
        }
        .map_err(rust_error)
    }

    /// step(t, measurement, command) -> array (4,): one control interval from time t [s], the
    /// measurement taken at t (four lengths [m] or a dict as SimulatedMachine.measure()
    /// returns) and the operator's command (x, z, pitch rates [m/s, m/s, rad/s]) for
    /// [t, t + h). Returns the four valve-flow references [m^3/s]: always finite and inside the
    /// valve and pump limits. A NaN sample or command is not an error: the supervisor rejects it
    /// and says so in `events`; a wrong shape raises ValueError.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        measurement: &Bound<'py, PyAny>,
        command: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = number("t", t)?;
        let m = self::measurement(measurement)?;
        let a = array("command", command)?;
        if a.shape != [3] {
            return Err(bad(
                "command",
                format!("expected shape (3,), got {}", shape_text(&a.shape)),
            ));
        }
        let command = OperatorCommand::new([a.data[0], a.data[1], a.data[2]]);
        let flows = self.controller.step(t, &m, &command).flows;
        Ok(vec1(py, flows.to_vec()))
    }

    /// The supervisor's events of the last step (onsets only): a list of dicts with time_s,
    /// kind (e.g. 'SensorNonFinite', 'SafeStop'), cylinder (1-4 or None) and message.
    #[getter]
    fn events<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.controller
            .events()
            .iter()
            .map(|e| event_dict(py, e))
            .collect()
    }

    /// What the last step did, as a dict: estimates, references, flow targets and references,
    /// whether the IK and MPC solved, the supervisor's status (safe_stop, fallback, rejected,
    /// held: the event kinds that held) and the wall times [us].
    #[getter]
    fn report<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        report_dict(py, self.controller.report())
    }

    /// The cylinder lengths [m] the null-space objective pulls towards.
    #[getter]
    fn desired_lengths<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.controller.desired_lengths().to_vec())
    }

    /// set_solver_limits(time_limit=None, max_iterations=None): forces the MPC's wall-clock
    /// limit [s] and iteration limit (None: the configured ones); the next solve starts cold.
    #[pyo3(signature = (time_limit=None, max_iterations=None))]
    fn set_solver_limits(
        &mut self,
        time_limit: Option<f64>,
        max_iterations: Option<u32>,
    ) -> PyResult<()> {
        self.controller
            .set_solver_limits(time_limit, max_iterations)
            .map_err(rust_error)
    }
}

/// The simulated machine of a scenario: sim-harness's `SimulatedMachine` (the nonlinear
/// four-cylinder hydraulic plant under gravity on the arm, its sensors, the scenario's faults)
/// and the scenario's operator script.
///
/// SimulatedMachine(scenario): built from a scenario file (RON), at rest at its initial
/// lengths. Per control interval k: state() (the truth at its start), measure() (what the
/// sensors deliver; each call draws new noise, so call it once per interval),
/// set_inputs(flows), advance(h).
#[pyclass(
    name = "SimulatedMachine",
    module = "hydraulic_arm_control",
    unsendable
)]
pub struct PyMachine {
    machine: SimulatedMachine,
    operator: Operator,
    setup: Setup,
    k: usize,
    time: f64,
    truth: Option<Truth>,
}

impl PyMachine {
    fn truth(&mut self) -> PyResult<Truth> {
        if let Some(t) = self.truth {
            return Ok(t);
        }
        let t = self.machine.begin_step(self.k).map_err(rust_error)?;
        self.truth = Some(t);
        Ok(t)
    }
}

#[pymethods]
impl PyMachine {
    #[new]
    fn new(scenario: PathBuf) -> PyResult<Self> {
        let setup = setup(scenario)?;
        let machine = SimulatedMachine::new(&setup).map_err(rust_error)?;
        let operator = Operator::new(&setup.scenario.operator).map_err(rust_error)?;
        Ok(Self {
            machine,
            operator,
            setup,
            k: 0,
            time: 0.0,
            truth: None,
        })
    }

    /// The scenario's control interval h [s].
    #[getter]
    fn control_interval(&self) -> f64 {
        self.setup.scenario.control_interval_s
    }

    /// The number of control intervals of the scenario's operator script.
    #[getter]
    fn steps(&self) -> PyResult<usize> {
        self.setup.scenario.steps().map_err(rust_error)
    }

    /// The index k of the current interval (advance() counts them).
    #[getter]
    fn interval(&self) -> usize {
        self.k
    }

    /// Simulated time [s] (the sum of the advance() steps).
    #[getter]
    fn time(&self) -> f64 {
        self.time
    }

    /// The true cylinder lengths at the start [m].
    #[getter]
    fn initial_lengths<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.setup.initial_lengths.as_slice().to_vec())
    }

    /// The lengths the sensors deliver before the first interval (noise, no faults): what a
    /// controller starts from (CartesianController.reset).
    fn first_measurement<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.machine.first_measurement();
        measurement_dict(py, &m)
    }

    /// The true state at the start of the current interval, as a dict [SI]: lengths,
    /// velocities, valve_flows, cap_pressures, rod_pressures (4,); supply_pressure,
    /// load_sense_pressure, pump_flow; pose (x, z, pitch), task_velocity (3,); relieving,
    /// cavitating.
    fn state<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.truth()?;
        let d = PyDict::new(py);
        for (key, v) in [
            ("lengths", t.lengths),
            ("velocities", t.velocities),
            ("valve_flows", t.valve_flows),
            ("cap_pressures", t.cap_pressures),
            ("rod_pressures", t.rod_pressures),
        ] {
            d.set_item(key, vec1(py, v.as_slice().to_vec()))?;
        }
        d.set_item("supply_pressure", t.supply_pressure)?;
        d.set_item("load_sense_pressure", t.load_sense_pressure)?;
        d.set_item("pump_flow", t.pump_flow)?;
        d.set_item("pose", vec1(py, t.pose.as_slice().to_vec()))?;
        d.set_item(
            "task_velocity",
            vec1(py, t.task_velocity.as_slice().to_vec()),
        )?;
        d.set_item("relieving", t.relieving)?;
        d.set_item("cavitating", t.cavitating)?;
        Ok(d)
    }

    /// What the sensors deliver at the start of the current interval (with the scenario's sensor
    /// faults), as a dict that CartesianController.step takes: lengths (4,), cap_pressures,
    /// rod_pressures (4,), supply_pressure, load_sense_pressure. Draws new noise on every call.
    fn measure<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = self.truth()?;
        let m = self.machine.observe(self.k, &t);
        measurement_dict(py, &m)
    }

    /// The operator's command (x, z, pitch rates) for the current interval: the scenario's
    /// script at the current time, with its operator faults.
    fn operator_command<'py>(&mut self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let h = self.setup.scenario.control_interval_s;
        let scripted: Vector3<f64> = self.operator.command(self.k as f64 * h, h);
        let c = self.machine.operator_command(self.k, scripted);
        vec1(py, c.velocity.to_vec())
    }

    /// The solver limits (time_limit [s], max_iterations) a scenario's solver fault sets from
    /// this interval on, when they change (a pair of Nones: back to the controller's own), or
    /// None. Pass them to CartesianController.set_solver_limits.
    fn solver_limits_change(&mut self) -> Option<(Option<f64>, Option<u32>)> {
        self.machine.solver_limits_change(self.k)
    }

    /// set_inputs(flows) -> array (4,): holds the valve-flow command (4,) [m^3/s] and the loads
    /// (gravity through the linkage, a fault's payload) over the current interval; returns the
    /// external cylinder forces applied [N].
    fn set_inputs<'py>(
        &mut self,
        py: Python<'py>,
        flows: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let flows = fixed::<4>("flows", flows)?;
        let t = self.truth()?;
        let forces = self.machine.apply(self.k, &t, &flows).map_err(rust_error)?;
        Ok(vec1(py, forces.as_slice().to_vec()))
    }

    /// advance(h): integrates the plant over h [s] with the inputs held, and moves to the next
    /// interval.
    fn advance(&mut self, h: f64) -> PyResult<()> {
        let h = number("h", h)?;
        if h <= 0.0 {
            return Err(bad("h", format!("{h} must be above zero")));
        }
        self.truth()?;
        self.machine.advance(h).map_err(rust_error)?;
        self.k += 1;
        self.time += h;
        self.truth = None;
        Ok(())
    }
}
