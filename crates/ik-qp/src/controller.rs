//! The per-step IK controller for the closed loop: reference integration, CLIK, the QP, and the
//! horizon references for the MPC (length targets and valve-flow targets, section 3.5).

use nalgebra::{Matrix3x4, Vector3, Vector4};

use crate::Error;
use crate::clik::{Clik, task_error};
use crate::config::{IkConfig, NullSpaceObjective};
use crate::formulation::{ConstraintReport, IkInput, IkQp, IkSolution, check_finite, unrealised};
use crate::mode::{ControlMode, HorizonMode};

/// What the IK needs from the arm: the stroke box, and the pose and cylinder-task Jacobian
/// `J_bar = J xi` (eq 3.48) at given cylinder lengths. Implemented for
/// [`arm_kinematics::Robot`]; tests can supply simpler arms.
pub trait CylinderKinematics {
    /// L_min per cylinder \[m\].
    fn cylinder_min(&self) -> Vector4<f64>;
    /// L_max per cylinder \[m\].
    fn cylinder_max(&self) -> Vector4<f64>;
    /// Pose (x, z, pitch) [m, m, rad] and `J_bar` = d pose / d L at `lengths` \[m\].
    ///
    /// # Errors
    /// [`Error::Kinematics`] where the linkage is not defined.
    fn pose_and_jacobian(
        &self,
        lengths: &Vector4<f64>,
    ) -> Result<(Vector3<f64>, Matrix3x4<f64>), Error>;

    /// The gradient in L of the balance objective `(x_com - x_c)^2 / 2` at `lengths` \[m\]
    /// with `payload` \[kg\] at the tool, `(x_com - x_c) d x_com / dL` \[m\]
    /// ([`crate::NullSpaceObjective::CentreOfMass`]). The default: this kinematics knows no
    /// masses, an error.
    ///
    /// # Errors
    /// [`Error::Kinematics`] where the kinematics is not defined or has no mass model.
    fn balance_gradient(
        &self,
        lengths: &Vector4<f64>,
        payload: f64,
    ) -> Result<Vector4<f64>, Error> {
        let _ = payload;
        Err(Error::Kinematics {
            lengths: [lengths[0], lengths[1], lengths[2], lengths[3]],
            message: "this kinematics has no mass model for the centre-of-mass objective".into(),
        })
    }
}

/// Piston areas per cylinder, supplied by the caller (the only hydraulic numbers this crate
/// knows): the flow target of a cylinder moving at `L_dot` is `A_C1 L_dot` when extending and
/// `A_C2 L_dot` when retracting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderAreas {
    extension: Vector4<f64>,
    retraction: Vector4<f64>,
}

impl CylinderAreas {
    /// Areas from A_C1 (cap side, extension) and A_C2 (rod side, retraction) per cylinder [m^2].
    ///
    /// # Errors
    /// [`Error::InvalidArea`] for a non-positive or non-finite area.
    pub fn new(extension: Vector4<f64>, retraction: Vector4<f64>) -> Result<Self, Error> {
        for (field, areas) in [("extension", &extension), ("retraction", &retraction)] {
            for (index, &value) in areas.iter().enumerate() {
                if !(value.is_finite() && value > 0.0) {
                    return Err(Error::InvalidArea {
                        field,
                        index,
                        value,
                    });
                }
            }
        }
        Ok(Self {
            extension,
            retraction,
        })
    }

    /// Valve-flow target Q = A_c L_dot [m^3/s], the area chosen by direction (eq 3.24-3.26
    /// scheduling: A_C1 for extension, A_C2 for retraction).
    pub fn flow(&self, velocity: &Vector4<f64>) -> Vector4<f64> {
        Vector4::from_fn(|i, _| {
            let area = if velocity[i] >= 0.0 {
                self.extension[i]
            } else {
                self.retraction[i]
            };
            area * velocity[i]
        })
    }
}

/// One point of a task reference trajectory, base frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TaskReference {
    /// x_ref (x, z, pitch) [m, m, rad].
    pub position: Vector3<f64>,
    /// x_dot_ref [m/s, m/s, rad/s].
    pub velocity: Vector3<f64>,
}

/// The controller's output of one step. The buffers have the horizon length and are reused.
#[derive(Debug, Clone, PartialEq)]
pub struct IkStep {
    /// Whether this is a solved step (`false`: the safe reference after an error).
    pub valid: bool,
    /// Cylinder velocity reference L_dot_ref [m/s]; zero in the safe reference.
    pub cylinder_velocity: Vector4<f64>,
    /// Length targets L_target\[k\] for k = 1..N \[m\] (index 0 is k = 1).
    pub length_targets: Vec<Vector4<f64>>,
    /// Valve-flow targets Q_target\[k\] for k = 1..N [m^3/s]: the flow that moves the cylinders from
    /// L_target[k-1] to L_target\[k\] in one interval, A_C1 or A_C2 by direction.
    pub flow_targets: Vec<Vector4<f64>>,
    /// Measured pose, forward kinematics of the measured lengths [m, m, rad].
    pub pose: Vector3<f64>,
    /// The reference used this step (base frame).
    pub reference: TaskReference,
    /// Task error e = x_ref - x [m, m, rad] (eq 3.32).
    pub error: Vector3<f64>,
    /// Task velocity the QP was asked for, x_dot_ref + K_p e + K_i int e [m/s, m/s, rad/s].
    pub task_velocity_command: Vector3<f64>,
    /// Task velocity the solution produces, J_bar L_dot [m/s, m/s, rad/s].
    pub task_velocity: Vector3<f64>,
    /// Constraints active or relaxed in this step's solve.
    pub report: ConstraintReport,
    /// Whether a cartesian constraint had to give in any horizon re-solve (Resolve mode).
    pub horizon_relaxed: bool,
    /// The CLIK integral after this step [m s, m s, rad s].
    pub clik_integral: Vector3<f64>,
    /// Smallest singular value of the selected J_bar.
    pub smallest_singular_value: f64,
    /// Damping lambda^2 applied (eq 2.34).
    pub damping: f64,
}

impl IkStep {
    fn new(horizon: usize, lengths: Vector4<f64>) -> Self {
        Self {
            valid: false,
            cylinder_velocity: Vector4::zeros(),
            length_targets: vec![lengths; horizon],
            flow_targets: vec![Vector4::zeros(); horizon],
            pose: Vector3::zeros(),
            reference: TaskReference::default(),
            error: Vector3::zeros(),
            task_velocity_command: Vector3::zeros(),
            task_velocity: Vector3::zeros(),
            report: ConstraintReport::default(),
            horizon_relaxed: false,
            clik_integral: Vector3::zeros(),
            smallest_singular_value: 0.0,
            damping: 0.0,
        }
    }
}

/// Where this step's reference comes from.
enum ReferenceSource<'a> {
    /// The controller's own integrated reference, extrapolated at constant velocity.
    Integrated,
    /// A caller's trajectory: element k is the reference at step k (k = 0 now).
    Trajectory(&'a [TaskReference]),
}

/// The IK of one manipulator: owns the QP, the CLIK integral, the integrated task reference and
/// the output buffers. One [`IkController::step`] per control interval; nothing is allocated per
/// step.
#[derive(Debug, Clone)]
pub struct IkController {
    config: IkConfig,
    qp: IkQp,
    clik: Clik,
    areas: CylinderAreas,
    mode: ControlMode,
    reference: TaskReference,
    desired_lengths: Vector4<f64>,
    cylinder_min: Vector4<f64>,
    cylinder_max: Vector4<f64>,
    /// The stroke box the commands keep to: the cylinder's shrunk by `limits.stroke_margin`.
    command_min: Vector4<f64>,
    command_max: Vector4<f64>,
    last_valid_lengths: Vector4<f64>,
    output: IkStep,
    /// The horizon's references integrated from future commands
    /// ([`IkController::step_with_future`]), N + 1 of them (allocated once).
    future: Vec<TaskReference>,
}

impl IkController {
    /// A controller at the initial configuration `initial_lengths` \[m\]: the reference starts at
    /// its pose, the CLIK integral at zero, and L_desired is the configured one or, by default, the
    /// initial configuration (thesis section 4.2.1).
    ///
    /// # Errors
    /// [`Error::InvalidConfig`], [`Error::NonFinite`], [`Error::OutsideStroke`] or
    /// [`Error::Kinematics`] for the initial configuration.
    pub fn new<K: CylinderKinematics>(
        config: IkConfig,
        areas: CylinderAreas,
        kinematics: &K,
        initial_lengths: &Vector4<f64>,
    ) -> Result<Self, Error> {
        let qp = IkQp::new(&config)?;
        let clik = Clik::new(&config.clik);
        let (cylinder_min, cylinder_max) = (kinematics.cylinder_min(), kinematics.cylinder_max());
        let margin = config.limits.stroke_margin;
        for i in 0..4 {
            if 2.0 * margin >= cylinder_max[i] - cylinder_min[i] {
                return Err(Error::InvalidConfig {
                    field: "limits.stroke_margin".into(),
                    value: margin.to_string(),
                    reason: "must be less than half of every cylinder's stroke",
                });
            }
        }
        let mut controller = Self {
            mode: config.mode,
            qp,
            clik,
            areas,
            reference: TaskReference::default(),
            desired_lengths: *initial_lengths,
            cylinder_min,
            cylinder_max,
            command_min: cylinder_min.add_scalar(margin),
            command_max: cylinder_max.add_scalar(-margin),
            last_valid_lengths: *initial_lengths,
            output: IkStep::new(config.horizon, *initial_lengths),
            future: vec![TaskReference::default(); config.horizon + 1],
            config,
        };
        controller.reset(kinematics, initial_lengths)?;
        Ok(controller)
    }

    /// Restart at `lengths` \[m\]: reference at its pose with zero velocity, integral zero, L_desired
    /// re-taken (unless configured), safe output.
    ///
    /// # Errors
    /// As [`IkController::new`].
    pub fn reset<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        lengths: &Vector4<f64>,
    ) -> Result<(), Error> {
        check_finite("initial_lengths", lengths.as_slice())?;
        self.check_stroke(lengths)?;
        let (pose, _) = kinematics.pose_and_jacobian(lengths)?;
        self.reference = TaskReference {
            position: pose,
            velocity: Vector3::zeros(),
        };
        self.desired_lengths = match self.config.null_space.desired_lengths {
            Some(desired) => {
                let desired = Vector4::from(desired);
                self.check_desired(&desired)?;
                desired
            }
            None => *lengths,
        };
        self.clik.reset();
        self.last_valid_lengths = *lengths;
        self.set_safe_output();
        self.output.pose = pose;
        self.output.reference = self.reference;
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    /// The extra rows ([`crate::ExtraRow`]: virtual walls, the tipping guard) of the following
    /// solves, at most [`crate::EXTRA_ROWS`] ([`crate::IkQp::set_extra_rows`]).
    pub fn set_extra_rows(&mut self, rows: &[crate::ExtraRow]) {
        self.qp.set_extra_rows(rows);
    }

    /// Sets the payload \[kg\] of the centre-of-mass objective
    /// ([`NullSpaceObjective::CentreOfMass`]) from an estimate; without that objective it
    /// changes nothing. Non-finite or negative values are ignored.
    pub fn set_payload(&mut self, payload_kg: f64) {
        if let NullSpaceObjective::CentreOfMass { payload_kg: p } =
            &mut self.config.null_space.objective
            && payload_kg.is_finite()
            && payload_kg >= 0.0
        {
            *p = payload_kg;
        }
    }

    /// The current control mode.
    pub fn mode(&self) -> ControlMode {
        self.mode
    }

    /// Switch the control mode. The reference stays where it is; switching to pitch-free drops the
    /// pitch integral.
    pub fn set_mode(&mut self, mode: ControlMode) {
        self.mode = mode;
        self.qp.set_task_selection(mode.task_selection());
    }

    /// The task reference that the next [`IkController::step`] will track (base frame).
    pub fn reference(&self) -> &TaskReference {
        &self.reference
    }

    /// Overwrite the integrated task reference (e.g. to jump to a new target).
    pub fn set_reference(&mut self, reference: TaskReference) {
        self.reference = reference;
    }

    /// L_desired of the null-space objective \[m\].
    pub fn desired_lengths(&self) -> &Vector4<f64> {
        &self.desired_lengths
    }

    /// Replace L_desired of the null-space objective \[m\] (eq 3.31).
    ///
    /// # Errors
    /// [`Error::InvalidConfig`] if a length is not finite or lies outside the stroke box.
    pub fn set_desired_lengths(&mut self, desired: &Vector4<f64>) -> Result<(), Error> {
        self.check_desired(desired)?;
        self.desired_lengths = *desired;
        Ok(())
    }

    fn check_desired(&self, desired: &Vector4<f64>) -> Result<(), Error> {
        for i in 0..4 {
            let value = desired[i];
            if !(value.is_finite()
                && value >= self.cylinder_min[i]
                && value <= self.cylinder_max[i])
            {
                return Err(Error::InvalidConfig {
                    field: format!("null_space.desired_lengths[{i}]"),
                    value: value.to_string(),
                    reason: "must lie inside the cylinder's stroke [L_min, L_max]",
                });
            }
        }
        Ok(())
    }

    /// The CLIK state.
    pub fn clik(&self) -> &Clik {
        &self.clik
    }

    /// The last output (after an error: the safe reference).
    pub fn output(&self) -> &IkStep {
        &self.output
    }

    /// One control step driven by the operator: `command` is the joystick task velocity
    /// `(x, z, pitch)` rates in the mode's frame [m/s, m/s, rad/s] (tool frame in
    /// [`ControlMode::ToolFrame`]), `measured_lengths` the cylinder lengths \[m\].
    ///
    /// This crate integrates the command into the task reference: the reference used now is the
    /// stored x_ref, with CLIK on first pulled into the cartesian box and to within the leash of
    /// the measured pose (so the feedback cannot run away while a limit holds the arm; with CLIK
    /// off the reference is the plain integral of the command); afterwards
    /// `x_ref <- x_ref + h x_dot_ref`. The horizon extrapolates the reference at constant
    /// velocity. A caller that integrates its own reference uses [`IkController::step_tracking`]
    /// with a one-element slice instead.
    ///
    /// # Errors
    /// Non-finite input, a measurement outside the stroke box by more than the tolerance, or a
    /// kinematics failure. The output then holds the safe reference (zero velocity, zero flow,
    /// length targets at the last valid measurement), readable through [`IkController::output`].
    pub fn step<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        command: &Vector3<f64>,
        measured_lengths: &Vector4<f64>,
    ) -> Result<&IkStep, Error> {
        let result = self.try_operator_step(kinematics, command, measured_lengths, &[]);
        self.finish(result)
    }

    /// One control step driven by the operator whose future commands are known:
    /// `commands[0]` is the command now (as in [`IkController::step`], which is this with one
    /// command) and `commands[k]` the one k intervals ahead, in the mode's frame. The reference
    /// now is integrated, boxed and leashed as in [`IkController::step`]; the reference k
    /// intervals ahead is that reference plus the integral of `commands[0..k]` (each turned into
    /// the base frame at the pitch reached), used by the horizon in [`HorizonMode::Resolve`]
    /// (beyond the slice, the last command is held). A command shaper that delays the
    /// operator's command knows its future exactly inside the delay.
    ///
    /// # Errors
    /// As [`IkController::step`], plus [`Error::EmptyReference`] for no command.
    pub fn step_with_future<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        commands: &[Vector3<f64>],
        measured_lengths: &Vector4<f64>,
    ) -> Result<&IkStep, Error> {
        let result = match commands.first() {
            None => Err(Error::EmptyReference),
            Some(now) if commands.len() == 1 => {
                self.try_operator_step(kinematics, now, measured_lengths, &[])
            }
            Some(now) => self.try_operator_step(kinematics, now, measured_lengths, &commands[1..]),
        };
        self.finish(result)
    }

    /// One control step tracking a given trajectory (base frame): `references[0]` is the
    /// reference now and `references[k]` the one k intervals ahead, used by the horizon in
    /// [`HorizonMode::Resolve`] (a shorter slice is extrapolated at its last velocity). The
    /// controller's own reference is set to `references[0]`; no leash or box clamp is applied.
    ///
    /// # Errors
    /// As [`IkController::step`], plus [`Error::EmptyReference`].
    pub fn step_tracking<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        references: &[TaskReference],
        measured_lengths: &Vector4<f64>,
    ) -> Result<&IkStep, Error> {
        let result = self.try_tracking_step(kinematics, references, measured_lengths);
        self.finish(result)
    }

    fn finish(&mut self, result: Result<(), Error>) -> Result<&IkStep, Error> {
        match result {
            Ok(()) => Ok(&self.output),
            Err(error) => {
                self.set_safe_output();
                Err(error)
            }
        }
    }

    fn set_safe_output(&mut self) {
        let hold = self.last_valid_lengths;
        let output = &mut self.output;
        output.valid = false;
        output.cylinder_velocity = Vector4::zeros();
        output
            .length_targets
            .iter_mut()
            .for_each(|target| *target = hold);
        output
            .flow_targets
            .iter_mut()
            .for_each(|flow| *flow = Vector4::zeros());
        output.task_velocity_command = Vector3::zeros();
        output.task_velocity = Vector3::zeros();
        output.report = ConstraintReport::default();
        output.horizon_relaxed = false;
    }

    fn check_stroke(&self, lengths: &Vector4<f64>) -> Result<(), Error> {
        let tolerance = self.config.stroke_tolerance;
        for i in 0..4 {
            let (min, max) = (self.cylinder_min[i], self.cylinder_max[i]);
            if lengths[i] < min - tolerance || lengths[i] > max + tolerance {
                return Err(Error::OutsideStroke {
                    cylinder: i,
                    length: lengths[i],
                    min,
                    max,
                    tolerance,
                });
            }
        }
        Ok(())
    }

    fn check_measurement(&self, measured_lengths: &Vector4<f64>) -> Result<(), Error> {
        check_finite("measured_lengths", measured_lengths.as_slice())?;
        self.check_stroke(measured_lengths)
    }

    fn try_operator_step<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        command: &Vector3<f64>,
        measured_lengths: &Vector4<f64>,
        future: &[Vector3<f64>],
    ) -> Result<(), Error> {
        check_finite("command", command.as_slice())?;
        for later in future {
            check_finite("commands", later.as_slice())?;
        }
        self.check_measurement(measured_lengths)?;
        let (pose, jacobian) = kinematics.pose_and_jacobian(measured_lengths)?;

        // The reference now: into the box, on the leash, pitch following the arm if free.
        let limits = &self.config.limits;
        let leash = &self.config.reference.leash;
        let mut position = self.reference.position;
        if self.mode == ControlMode::LinearPitchFree {
            position[2] = pose[2];
        }
        // The pull only matters for the feedback; open loop the reference stays the plain integral
        // of the command, so that drift shows in the error.
        if self.clik.enabled() {
            for j in 0..3 {
                if self.config.reference.clamp_to_box {
                    position[j] =
                        position[j].clamp(limits.cartesian_min[j], limits.cartesian_max[j]);
                }
                position[j] = position[j].clamp(pose[j] - leash[j], pose[j] + leash[j]);
            }
        }
        let velocity = self.mode.command_to_base(command, position[2]);
        self.reference = TaskReference { position, velocity };

        if future.is_empty() {
            self.solve_step(
                kinematics,
                measured_lengths,
                pose,
                jacobian,
                ReferenceSource::Integrated,
            )?;
        } else {
            // The references ahead, integrated from the known future commands (into the buffer
            // made at start; taken out for the solve and put back, so nothing is allocated).
            let mut references = std::mem::take(&mut self.future);
            let count = references.len().min(future.len() + 1);
            references[0] = self.reference;
            for k in 1..count {
                let previous = references[k - 1];
                let position = previous.position + previous.velocity * self.config.interval;
                let velocity = self.mode.command_to_base(&future[k - 1], position[2]);
                references[k] = TaskReference { position, velocity };
            }
            let solved = self.solve_step(
                kinematics,
                measured_lengths,
                pose,
                jacobian,
                ReferenceSource::Trajectory(&references[..count]),
            );
            self.future = references;
            solved?;
        }

        // Advance the integrated reference.
        self.reference.position += velocity * self.config.interval;
        Ok(())
    }

    fn try_tracking_step<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        references: &[TaskReference],
        measured_lengths: &Vector4<f64>,
    ) -> Result<(), Error> {
        let Some(first) = references.first() else {
            return Err(Error::EmptyReference);
        };
        for reference in references {
            check_finite("references.position", reference.position.as_slice())?;
            check_finite("references.velocity", reference.velocity.as_slice())?;
        }
        self.check_measurement(measured_lengths)?;
        let (pose, jacobian) = kinematics.pose_and_jacobian(measured_lengths)?;
        let mut first = *first;
        if self.mode == ControlMode::LinearPitchFree {
            first.position[2] = pose[2];
            first.velocity[2] = 0.0;
        }
        self.reference = first;
        self.solve_step(
            kinematics,
            measured_lengths,
            pose,
            jacobian,
            ReferenceSource::Trajectory(references),
        )
    }

    /// The reference k intervals ahead.
    fn horizon_reference(&self, source: &ReferenceSource<'_>, k: usize) -> TaskReference {
        let h = self.config.interval;
        let mut reference = match source {
            ReferenceSource::Integrated => TaskReference {
                position: self.reference.position + self.reference.velocity * (k as f64 * h),
                velocity: self.reference.velocity,
            },
            ReferenceSource::Trajectory(points) => match points.get(k) {
                Some(point) => *point,
                None => {
                    let last_index = points.len() - 1;
                    let last = points[last_index];
                    TaskReference {
                        position: last.position + last.velocity * ((k - last_index) as f64 * h),
                        velocity: last.velocity,
                    }
                }
            },
        };
        if self.mode == ControlMode::LinearPitchFree {
            reference.velocity[2] = 0.0;
        }
        reference
    }

    /// The corrected task velocity of eq 3.32 and the error, for a reference and a pose.
    fn corrected_velocity(
        &self,
        reference: &TaskReference,
        pose: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let mut error = task_error(&reference.position, pose);
        if self.mode == ControlMode::LinearPitchFree {
            error[2] = 0.0;
        }
        let command = reference.velocity + self.clik.feedback(&error);
        (error, command)
    }

    /// The next length of a horizon, moving at `velocity` for one interval but never further past
    /// the stroke than it already is.
    fn advance(&self, lengths: &Vector4<f64>, velocity: &Vector4<f64>) -> Vector4<f64> {
        let h = self.config.interval;
        Vector4::from_fn(|i, _| {
            let next = lengths[i] + h * velocity[i];
            if velocity[i] > 0.0 {
                next.min(self.command_max[i].max(lengths[i]))
            } else {
                next.max(self.command_min[i].min(lengths[i]))
            }
        })
    }

    /// Scale a solution into the total-flow budget (pump limit, eq 3.63 seen from the IK): if
    /// `sum_i |Q_i(L_dot)|` exceeds [`crate::Limits::total_flow_max`], every cylinder velocity is
    /// multiplied by the same factor, so the tool keeps its direction and only slows down; the
    /// stroke and velocity bounds of the QP still hold (they contain zero, so a shorter step
    /// stays inside them). The task coordinates no longer realised are marked saturated, which
    /// stops the CLIK integral while the pump is the limit.
    fn fit_flow_budget(&self, solution: &mut IkSolution, command: &Vector3<f64>) {
        let Some(budget) = self.config.limits.total_flow_max else {
            return;
        };
        let total: f64 = self
            .areas
            .flow(&solution.cylinder_velocity)
            .iter()
            .map(|q| q.abs())
            .sum();
        if total <= budget {
            return;
        }
        let scale = budget / total;
        solution.cylinder_velocity *= scale;
        solution.task_velocity *= scale;
        solution.report.flow_scaled = Some(scale);
        let slowed = unrealised(&self.qp.task_selection(), &solution.task_velocity, command);
        for (saturated, slowed) in solution.report.saturated.iter_mut().zip(slowed) {
            *saturated |= slowed;
        }
    }

    /// The `L_desired` the QP's null-space term sees at `lengths`: the configured one (eq 3.31),
    /// or for the centre-of-mass objective `L - e_L` with `e_L` the balance gradient, so that
    /// the QP's `L - L_desired` is that gradient.
    fn null_space_target<K: CylinderKinematics>(
        &self,
        kinematics: &K,
        lengths: &Vector4<f64>,
    ) -> Result<Vector4<f64>, Error> {
        match self.config.null_space.objective {
            NullSpaceObjective::DesiredLengths => Ok(self.desired_lengths),
            NullSpaceObjective::CentreOfMass { payload_kg } => {
                Ok(lengths - kinematics.balance_gradient(lengths, payload_kg)?)
            }
        }
    }

    /// The stroke box the commands keep to at the measured `lengths`: the box shrunk by the
    /// stroke margin, widened to a length inside the margin band (see [`Self::solve_step`]).
    fn band_bounds(&self, lengths: &Vector4<f64>) -> (Vector4<f64>, Vector4<f64>) {
        let min = Vector4::from_fn(|i, _| {
            let l = lengths[i];
            if l.is_finite() && l < self.command_min[i] {
                l.max(self.cylinder_min[i])
            } else {
                self.command_min[i]
            }
        });
        let max = Vector4::from_fn(|i, _| {
            let l = lengths[i];
            if l.is_finite() && l > self.command_max[i] {
                l.min(self.cylinder_max[i])
            } else {
                self.command_max[i]
            }
        });
        (min, max)
    }

    fn solve_step<K: CylinderKinematics>(
        &mut self,
        kinematics: &K,
        measured_lengths: &Vector4<f64>,
        pose: Vector3<f64>,
        jacobian: Matrix3x4<f64>,
        source: ReferenceSource<'_>,
    ) -> Result<(), Error> {
        let h = self.config.interval;
        let reference = self.reference;
        let (error, command) = self.corrected_velocity(&reference, &pose);
        // Inside the stroke margin (between the stop and the box the commands keep to) the
        // bound is the measured length itself: no further motion towards the stop, and no push
        // out of the band either, so that a cylinder at rest on its stop (a parked machine)
        // stays there with the sticks neutral. Beyond the stop itself the bound is the stop.
        let (command_min, command_max) = self.band_bounds(measured_lengths);
        let input = IkInput {
            cylinder_jacobian: jacobian,
            pose,
            lengths: *measured_lengths,
            cylinder_min: command_min,
            cylinder_max: command_max,
            task_velocity: command,
            desired_lengths: self.null_space_target(kinematics, measured_lengths)?,
        };
        let mut solution = *self.qp.solve(&input)?;
        self.fit_flow_budget(&mut solution, &command);

        // Anti-windup integration with this step's saturation.
        let unrealised = command - solution.task_velocity;
        self.clik.integrate(
            &error,
            &unrealised,
            &solution.report.saturated,
            &self.qp.task_selection(),
            h,
        );

        // Horizon.
        let horizon = self.config.horizon;
        // The horizon starts from the measurement projected onto the stroke box: a length
        // measured beyond an end stop (noise, within the stroke tolerance) is the stop itself,
        // and targets beyond it would ask the MPC to push the cylinder into its stop, stalling
        // it at supply pressure and saturating the load-sensing pump.
        let mut previous = Vector4::from_fn(|i, _| {
            measured_lengths[i].clamp(self.cylinder_min[i], self.cylinder_max[i])
        });
        let mut velocity = solution.cylinder_velocity;
        let mut horizon_relaxed = solution.report.any_relaxed();
        for k in 0..horizon {
            if k > 0 && self.config.horizon_mode == HorizonMode::Resolve {
                let (predicted_pose, predicted_jacobian) =
                    kinematics.pose_and_jacobian(&previous)?;
                let predicted_reference = self.horizon_reference(&source, k);
                let (_, predicted_command) =
                    self.corrected_velocity(&predicted_reference, &predicted_pose);
                let predicted = IkInput {
                    cylinder_jacobian: predicted_jacobian,
                    pose: predicted_pose,
                    lengths: previous,
                    task_velocity: predicted_command,
                    desired_lengths: self.null_space_target(kinematics, &previous)?,
                    ..input
                };
                let mut predicted_solution = *self.qp.solve(&predicted)?;
                self.fit_flow_budget(&mut predicted_solution, &predicted_command);
                velocity = predicted_solution.cylinder_velocity;
                horizon_relaxed |= predicted_solution.report.any_relaxed();
            }
            let next = self.advance(&previous, &velocity);
            self.output.length_targets[k] = next;
            self.output.flow_targets[k] = self.areas.flow(&((next - previous) / h));
            previous = next;
        }

        self.last_valid_lengths = *measured_lengths;
        let output = &mut self.output;
        output.valid = true;
        output.cylinder_velocity = solution.cylinder_velocity;
        output.pose = pose;
        output.reference = reference;
        output.error = error;
        output.task_velocity_command = command;
        output.task_velocity = solution.task_velocity;
        output.report = solution.report;
        output.horizon_relaxed = horizon_relaxed;
        output.clik_integral = *self.clik.integral();
        output.smallest_singular_value = solution.smallest_singular_value;
        output.damping = solution.damping;
        Ok(())
    }
}
