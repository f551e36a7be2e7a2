//! One operator session: the closed loop of sim-harness stepped one control interval at a time
//! with the operator's live command, and its recording.
//!
//! A [`Session`] owns a [`SimulatedMachine`], a [`SelectedController`] and a
//! [`Stepper`] (`sim_harness::closed_loop`), the same per-interval step that `closed_loop::run_with` uses for a
//! scripted run, so a live session and the replay of its recording cannot diverge. It holds the
//! command of the sticks (neutral, zero, until the page sends one, and again when every input
//! is released or the page is gone); [`Session::step`] runs one interval with it and records it.
//! Switches rebuild the controller at the current state; fault buttons inject a fault at the
//! next interval through the machine's fault injector. The controller is the one the scenario's
//! `controller` field selects (the CLIK-QP + MPC cascade or the unified task-space MPC of
//! docs/unified-mpc.md, [`SelectedController`]); the page shows which, and can switch between them live
//! (rebuilt at the current state, as any switch); the CLIK switch is refused while the unified
//! MPC runs (it has no CLIK). [`Session::scenario`] is the session as a
//! scenario: its operator segments (one per run of equal commands) and the injected faults,
//! which `cargo xtask square --scenario FILE` replays.

use std::path::{Path, PathBuf};

use nalgebra::{Vector3, Vector4};
use sim_harness::arm_control::worksite::Wall;
use sim_harness::arm_control::{
    Controller, ControllerConfig, ControllerKind, OperatorCommand, SelectedController,
    UnifiedSettings,
};
use sim_harness::closed_loop::Stepper;
use sim_harness::fault::{Fault, FaultKind};
use sim_harness::ik_qp::ControlMode;
use sim_harness::operator::{OperatorScript, Segment};
use sim_harness::plant::SimulatedMachine;
use sim_harness::scenario::{MAX_STEPS, Scenario, Setup};

use crate::protocol::{
    ClientMessage, ControllerChoice, Drawing, EstimatorChoice, FaultButton, Frame, Hello,
    ServerMessage, Settings,
};
use crate::walls::SiteWalls;

/// The command of a stick at full deflection: 0.1 m/s in x and z (the speed of the thesis's
/// square, scenarios/square/), 0.1 rad/s in pitch. CHOICE: the IK slows any command the pump
/// cannot feed along its direction, so full deflection is never more than the machine can do.
pub const FULL_SPEED: [f64; 3] = [0.1, 0.1, 0.1];

/// What can go wrong in a session (one line each; the session itself goes on).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The simulation or the controller failed.
    #[error(transparent)]
    Simulation(#[from] sim_harness::Error),
    /// The controller refused its settings.
    #[error(transparent)]
    Controller(#[from] sim_harness::arm_control::Error),
    /// The session cannot be saved as it is.
    #[error("cannot save the session: {0}")]
    Save(String),
    /// Writing the recording failed.
    #[error("could not write {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Result of this module.
pub type Result<T> = std::result::Result<T, Error>;

/// A live run of one scenario's machine and controller (see the module docs).
#[derive(Debug)]
pub struct Session {
    setup: Setup,
    base: PathBuf,
    machine: SimulatedMachine,
    controller: SelectedController,
    config: ControllerConfig,
    /// The unified MPC's settings a switch to it uses: the scenario's, or the defaults when the
    /// scenario runs the cascade.
    unified: UnifiedSettings,
    stepper: Stepper,
    command: Vector3<f64>,
    commands: Vec<[f64; 3]>,
    injected: Vec<Fault>,
    changed_at: Option<f64>,
    stopped: Option<String>,
    estimator: EstimatorChoice,
    /// The emergency stop: latched by the station, kept across rebuilds of the controller and
    /// restarts of the session, and applied again to every new controller.
    emergency_stop: bool,
    /// When the emergency stop was first pressed (a scenario cannot hold one, so the session is
    /// no longer saved) \[s\].
    stopped_at: Option<f64>,
    /// The virtual walls: the scenario's and the placed ones, the tool's travel, the wall stop.
    walls: SiteWalls,
}

impl Session {
    /// The session of `setup` (a scenario loaded from the folder `base`, against which its robot
    /// and hydraulics paths are resolved when the session is saved), at the scenario's start,
    /// neutral. The scenario's own operator script is not used (a predefined path neither: the
    /// sticks drive the arm); its faults are.
    ///
    /// # Errors
    /// A scenario the plant or the controller rejects.
    pub fn new(mut setup: Setup, base: &Path) -> Result<Self> {
        if setup.scenario.operator.path().is_some() {
            setup.scenario.operator = OperatorScript::Segments(vec![Segment {
                duration_s: setup.scenario.control_interval_s,
                velocity: [0.0; 3],
            }]);
        }
        let mut machine = SimulatedMachine::new(&setup)?;
        let config = setup.scenario.controller_config();
        let mut controller = SelectedController::new(
            config.clone(),
            &setup.scenario.controller,
            &setup.robot,
            &setup.nominal_hydraulics,
        )?;
        controller.reset_at(&machine.first_measurement(), &setup.initial_lengths)?;
        let unified = controller.unified_settings().cloned().unwrap_or_default();
        let stepper = Stepper::new(&setup)?;
        let walls = SiteWalls::new(
            config.worksite.walls.clone(),
            setup.initial_lengths.into(),
            setup
                .robot
                .evaluate(&setup.initial_lengths)
                .map(|e| [e.pose.x, e.pose.y])
                .map_err(sim_harness::Error::from)?,
        );
        let estimator = match config.estimator {
            sim_harness::arm_control::estimator::EstimatorKind::FiniteDifference => {
                EstimatorChoice::FiniteDifference
            }
            _ => EstimatorChoice::Kalman,
        };
        Ok(Self {
            base: base.to_path_buf(),
            machine,
            controller,
            config,
            unified,
            stepper,
            command: Vector3::zeros(),
            commands: Vec::new(),
            injected: Vec::new(),
            changed_at: None,
            stopped: None,
            estimator,
            emergency_stop: false,
            stopped_at: None,
            walls,
            setup,
        })
    }

    /// The same scenario from its start again; a latched emergency stop stays latched (a
    /// restart is not its reset).
    ///
    /// # Errors
    /// As [`Session::new`].
    pub fn restarted(&self) -> Result<Self> {
        let mut fresh = Self::new(self.setup.clone(), &self.base)?;
        if self.emergency_stop {
            fresh.emergency_stop();
        }
        Ok(fresh)
    }

    /// The emergency stop (ISO 13850): latches the controller's operator stop (from the next
    /// interval on zero flow to every valve, the supervisor's safe stop with the operator's
    /// reason) and sets the command neutral. It stays latched, across switches and restarts,
    /// until [`Session::reset_emergency_stop`].
    pub fn emergency_stop(&mut self) {
        self.command = Vector3::zeros();
        self.emergency_stop = true;
        if self.stopped_at.is_none() {
            self.stopped_at = Some(self.time());
        }
        self.controller.operator_stop();
    }

    /// Resets the emergency stop, only with the command neutral; a reset starts nothing (the
    /// arm restarts as after any safe stop, at the measured state, with the stick neutral).
    ///
    /// # Errors
    /// Not latched, or a command that is not neutral (one line each; the stop stays latched).
    pub fn reset_emergency_stop(&mut self) -> std::result::Result<(), String> {
        if !self.emergency_stop {
            return Err("the emergency stop is not pressed".into());
        }
        let command = OperatorCommand::new(self.command.into());
        if self.command.iter().any(|v| *v != 0.0)
            || !self.controller.release_operator_stop(&command)
        {
            return Err(
                "emergency stop not reset: let go of every input first (a reset is accepted only with every input neutral)"
                    .into(),
            );
        }
        self.emergency_stop = false;
        Ok(())
    }

    /// Whether the emergency stop is latched.
    pub fn emergency_stopped(&self) -> bool {
        self.emergency_stop
    }

    /// Whether the controller itself holds the operator's stop latched (the station's latch
    /// applied to the controller in use).
    pub fn controller_stop_latched(&self) -> bool {
        self.controller.operator_stop_latched()
    }

    /// The control interval h \[s\].
    pub fn control_interval(&self) -> f64 {
        self.setup.scenario.control_interval_s
    }

    /// The time of the next interval \[s\].
    pub fn time(&self) -> f64 {
        self.stepper.next_time()
    }

    /// The command held now \[m/s, m/s, rad/s\].
    pub fn command(&self) -> [f64; 3] {
        self.command.into()
    }

    /// Why the run stopped, once a stop rule ended it.
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    /// Sets the sticks: each value a fraction in \[-1, 1\] of [`FULL_SPEED`].
    ///
    /// # Errors
    /// A value that is not finite or outside \[-1, 1\], the field named (the command is then
    /// neutral).
    pub fn input(&mut self, x: f64, z: f64, pitch: f64) -> std::result::Result<(), String> {
        let message = ClientMessage::Input { x, z, pitch };
        if let Err(e) = message.validate() {
            self.release();
            return Err(e.to_string());
        }
        self.command = Vector3::new(x * FULL_SPEED[0], z * FULL_SPEED[1], pitch * FULL_SPEED[2]);
        Ok(())
    }

    /// Every input released, or the page gone: neutral, the controller holds the arm.
    pub fn release(&mut self) {
        self.command = Vector3::zeros();
    }

    /// The settings in force.
    pub fn settings(&self) -> Settings {
        Settings {
            mode: self.controller.mode(),
            clik: self.config.ik.clik.enabled,
            null_space: self.config.ik.null_space.enabled,
            estimator: self.estimator,
            controller: self.controller_choice(),
        }
    }

    /// Which controller runs.
    pub fn controller_choice(&self) -> ControllerChoice {
        match self.controller {
            SelectedController::Cascade(_) => ControllerChoice::Cascade,
            SelectedController::Unified(_) => ControllerChoice::Unified,
        }
    }

    /// The greeting: the machine's geometry and limits.
    ///
    /// # Errors
    /// Kinematics outside the linkage domain (not for a validated robot).
    pub fn hello(&self) -> Result<Hello> {
        let robot = &self.setup.robot;
        let workspace = sim_harness::arm_kinematics::workspace::sample_box(robot, 7)
            .map_err(sim_harness::Error::from)?
            .iter()
            .map(|s| [s.pose[0], s.pose[1]])
            .collect();
        let limits = &self.config.ik.limits;
        Ok(Hello {
            scenario: self.setup.scenario.name.clone(),
            control_interval_s: self.control_interval(),
            full_speed: FULL_SPEED,
            l_min: robot.cylinder_min().into(),
            l_max: robot.cylinder_max().into(),
            cartesian_min: limits.cartesian_min,
            cartesian_max: limits.cartesian_max,
            workspace,
            pump_flow_limit: self.config.mpc.pump_flow_limit,
            settings: self.settings(),
            link_timeout_s: crate::link::StationSettings::default()
                .link_timeout
                .as_secs_f64(),
            send_interval_s: crate::link::PAGE_SEND_INTERVAL_S,
        })
    }

    /// Runs one control interval with the command held, records the command, and returns what
    /// the page draws; `Ok(None)` once the run has stopped (see [`Session::stopped`]).
    ///
    /// # Errors
    /// A failure of the simulation (the session is then stopped with it as the reason).
    pub fn step(&mut self) -> Result<Option<Frame>> {
        if self.stopped.is_some() {
            return Ok(None);
        }
        if self.commands.len() >= MAX_STEPS {
            self.stopped = Some(format!(
                "the session reached {MAX_STEPS} control intervals, the most a recording holds"
            ));
            return Ok(None);
        }
        let k = self.stepper.next_index();
        let interval =
            match self
                .stepper
                .step(&mut self.machine, &mut self.controller, self.command, None)
            {
                Ok(interval) => interval,
                Err(e) => {
                    self.stopped = Some(e.to_string());
                    return Err(e.into());
                }
            };
        self.commands.push(self.command.into());
        let r = &interval.record;
        let robot = &self.setup.robot;
        let drawing = robot
            .joint_angles(&Vector4::from(r.lengths))
            .and_then(|q| robot.skeleton(&q))
            .map_err(sim_harness::Error::from)?;
        let xz = |v: nalgebra::Vector2<f64>| [v[0], v[1]];
        let safe_stop = self.controller.report().supervisor.mode
            == sim_harness::arm_control::supervisor::Mode::SafeStop;
        let base = self
            .controller
            .mode()
            .command_to_base(&self.command, r.pose[2]);
        let commanded = [base[0], base[1]];
        self.walls.observe(
            r.lengths,
            [r.pose[0], r.pose[1]],
            [r.task_velocity[0], r.task_velocity[1]],
            self.setup.scenario.control_interval_s,
            commanded,
            self.controller.events(),
            safe_stop,
        );
        let frame = Frame {
            t: r.time,
            pose: r.pose,
            reference: r.reference,
            command: self.command.into(),
            accepted: r.command,
            error_m: (r.reference[0] - r.pose[0]).hypot(r.reference[1] - r.pose[1]),
            lengths: r.lengths,
            drawing: Drawing {
                ground: xz(drawing.ground),
                joints: drawing.joints.map(xz),
                tool: xz(drawing.tool_point),
                cylinders: drawing.cylinders.map(|(a, b)| [xz(a), xz(b)]),
                four_bar: drawing.four_bar.map(xz),
            },
            valve_flows: r.valve_flows,
            flow_references: r.flow_references,
            pump_flow: r.pump_flow,
            cap_pressures: r.cap_pressures,
            rod_pressures: r.rod_pressures,
            supply_pressure: r.supply_pressure,
            events: self
                .controller
                .events()
                .iter()
                .map(ToString::to_string)
                .collect(),
            safe_stop,
            emergency_stop: self.emergency_stop,
            fault_active: self.machine.fault_active(k),
            settings: self.settings(),
            lag_s: 0.0,
            link_lost: false,
            walls: self.walls.views(),
            wall_clearance_m: self.walls.clearance(robot),
            wall_stop: self.walls.stop().map(str::to_owned),
        };
        if let Some(reason) = interval.stop_reason {
            self.stopped = Some(reason);
        } else if self.walls.blocks(
            [r.reference[0], r.reference[1]],
            self.config.worksite.wall_margin_m,
        ) {
            // The operator's path held out of the walls, as the IK holds the tool (walls.rs).
            self.stepper.restart_reference_at(robot, &r.lengths)?;
        }
        Ok(Some(frame))
    }

    /// Applies a message from the page (other than the sticks, which [`Session::input`] takes,
    /// and `restart`, which the server does by replacing the session) and returns the answer to
    /// show.
    ///
    /// # Errors
    /// Settings the controller refuses, or a save that fails; the session goes on unchanged.
    pub fn apply(&mut self, message: &ClientMessage, record_dir: &Path) -> Result<ServerMessage> {
        let notice = |message: String| Ok(ServerMessage::Notice { message });
        match message {
            ClientMessage::Input { x, z, pitch } => match self.input(*x, *z, *pitch) {
                Ok(()) => notice(String::new()),
                Err(message) => Ok(ServerMessage::Error { message }),
            },
            ClientMessage::Release => {
                self.release();
                notice("neutral: the controller holds the arm".into())
            }
            ClientMessage::Mode { mode } => {
                self.set_mode(*mode);
                notice(format!("control mode {mode:?}"))
            }
            ClientMessage::Clik { enabled } => {
                if self.controller_choice() == ControllerChoice::Unified {
                    return Ok(ServerMessage::Error {
                        message: "CLIK is the cascade's task-space feedback; the unified MPC has none to switch (its integral action is the flow-disturbance estimate): switch to the cascade first".into(),
                    });
                }
                let mut config = self.config.clone();
                config.ik.clik.enabled = *enabled;
                self.rebuild(config)?;
                notice(format!("CLIK {}", on_off(*enabled)))
            }
            ClientMessage::NullSpace { enabled } => {
                let mut config = self.config.clone();
                config.ik.null_space.enabled = *enabled;
                self.rebuild(config)?;
                notice(format!("null-space objective {}", on_off(*enabled)))
            }
            ClientMessage::Estimator { estimator } => {
                let mut config = self.config.clone();
                config.estimator = estimator.kind(self.setup.scenario.sensors.length_std_m);
                self.rebuild(config)?;
                self.estimator = *estimator;
                notice(format!("estimator {estimator:?}"))
            }
            ClientMessage::Fault { fault } => {
                let injected = self.inject(*fault)?;
                notice(format!(
                    "injected at t = {:.2} s: {}{}",
                    injected.start_s,
                    injected.kind.describe(),
                    injected
                        .duration_s
                        .map(|d| format!(" for {d:.1} s"))
                        .unwrap_or_default()
                ))
            }
            ClientMessage::Save { name } => {
                let path = self.save(record_dir, name)?;
                Ok(ServerMessage::Saved {
                    path: path.display().to_string(),
                    steps: self.commands.len(),
                })
            }
            ClientMessage::Restart => notice("restart is the server's".into()),
            ClientMessage::WallAtTool => self.place_wall(),
            ClientMessage::ClearWalls => self.clear_walls(),
            ClientMessage::Stop => {
                self.emergency_stop();
                notice("EMERGENCY STOP: zero flow, the arm is held; let go of every input, then reset".into())
            }
            ClientMessage::ResetStop => match self.reset_emergency_stop() {
                Ok(()) => notice(
                    "emergency stop reset: the arm restarts held where it stands (it does not move until you drive)"
                        .into(),
                ),
                Err(message) => Ok(ServerMessage::Error { message }),
            },
            ClientMessage::Controller { controller } => {
                if *controller == self.controller_choice() {
                    return notice(format!(
                        "the {} controller runs already",
                        self.controller.name()
                    ));
                }
                let kind = match controller {
                    ControllerChoice::Cascade => ControllerKind::Cascade,
                    ControllerChoice::Unified => ControllerKind::Unified(self.unified.clone()),
                };
                self.rebuild_as(self.config.clone(), &kind)?;
                notice(format!(
                    "controller: {}",
                    match controller {
                        ControllerChoice::Cascade => "the CLIK-QP + MPC cascade",
                        ControllerChoice::Unified => "the unified task-space MPC",
                    }
                ))
            }
        }
    }

    /// Places the wall at the tool (`crate::walls`: across the tool's direction of travel,
    /// just ahead of it) in the running controller, every other state of it kept; returns the
    /// line the page shows, an error line where the wall is refused. A scenario holds one set
    /// of walls, so a session with a placed wall is no longer saved.
    ///
    /// # Errors
    /// The controller refuses the walls (not for a wall this places).
    pub fn place_wall(&mut self) -> Result<ServerMessage> {
        let (wall, placed) = match self
            .walls
            .wall_at_tool(&self.config.worksite, &self.setup.robot)
        {
            Ok(placed) => placed,
            Err(message) => return Ok(ServerMessage::Error { message }),
        };
        let mut walls = self.walls.all();
        walls.push(wall.clone());
        self.set_walls(walls)?;
        self.walls.push(wall);
        let stops = match self.controller {
            SelectedController::Cascade(_) => format!(
                "the IK stops the arm {:.0} mm off it",
                self.config.worksite.wall_margin_m * 1e3
            ),
            SelectedController::Unified(_) => format!(
                "the unified MPC has no wall rows: the supervisor stops the arm {:.0} mm past it",
                self.config.worksite.wall_stop_depth_m * 1e3
            ),
        };
        Ok(ServerMessage::Notice {
            message: format!("{placed}: {stops}"),
        })
    }

    /// Removes the walls the operator placed (the scenario's stay), every other state of the
    /// controller kept; returns the line the page shows.
    ///
    /// # Errors
    /// The controller refuses the walls (not for the scenario's, which it was built with).
    pub fn clear_walls(&mut self) -> Result<ServerMessage> {
        if self.walls.placed() == 0 {
            return Ok(ServerMessage::Error {
                message: "no placed walls to clear".into(),
            });
        }
        let mut walls = self.walls.clone();
        let n = walls.clear();
        self.set_walls(walls.all())?;
        self.walls = walls;
        Ok(ServerMessage::Notice {
            message: format!("{n} placed wall(s) cleared"),
        })
    }

    fn set_walls(&mut self, walls: Vec<Wall>) -> Result<()> {
        self.controller.set_walls(walls.clone())?;
        self.config.worksite.walls = walls;
        self.mark_changed();
        Ok(())
    }

    /// Switches the control mode (the IK's reference stays where it is).
    pub fn set_mode(&mut self, mode: ControlMode) {
        if mode != self.controller.mode() {
            self.controller.set_mode(mode);
            self.config.ik.mode = mode;
            // The operator's path is integrated in the new mode's frame from now on.
            self.stepper.set_mode(mode);
            self.mark_changed();
        }
    }

    fn mark_changed(&mut self) {
        if self.changed_at.is_none() {
            self.changed_at = Some(self.time());
        }
    }

    /// A new controller with `config`, started at the machine's current state: its references
    /// at the true lengths (a simulation knows them), the null-space target kept.
    fn rebuild(&mut self, config: ControllerConfig) -> Result<()> {
        let kind = self.controller.kind();
        self.rebuild_as(config, &kind)
    }

    /// [`Session::rebuild`] with the controller `kind` (the cascade or the unified MPC).
    fn rebuild_as(&mut self, mut config: ControllerConfig, kind: &ControllerKind) -> Result<()> {
        config.ik.mode = self.controller.mode();
        if config.ik.null_space.desired_lengths.is_none() {
            config.ik.null_space.desired_lengths = Some(self.controller.desired_lengths());
        }
        let mut controller = SelectedController::new(
            config.clone(),
            kind,
            &self.setup.robot,
            &self.setup.nominal_hydraulics,
        )?;
        let k = self.stepper.next_index();
        let truth = self.machine.begin_step(k)?;
        let lengths: [f64; 4] = truth.lengths.into();
        controller.reset_at(
            &sim_harness::arm_control::Measurement::lengths(lengths),
            &truth.lengths,
        )?;
        self.stepper
            .restart_reference_at(&self.setup.robot, &lengths)?;
        // The station's latch outlives the controller it was pressed on.
        if self.emergency_stop {
            controller.operator_stop();
        }
        self.controller = controller;
        self.config = config;
        self.mark_changed();
        Ok(())
    }

    /// Injects the fault of a button from the next interval on; returns it as the recording
    /// lists it.
    ///
    /// # Errors
    /// A fault the injector refuses (not for the buttons' values).
    pub fn inject(&mut self, button: FaultButton) -> Result<Fault> {
        let (duration, kind) = match button {
            FaultButton::SensorNoise => (
                1.0,
                FaultKind::SensorNoise {
                    cylinder: 3,
                    std_m: 0.002,
                },
            ),
            FaultButton::SensorStuck => (0.5, FaultKind::SensorStuck { cylinder: 3 }),
            FaultButton::ValveHalfFlow => (
                1.5,
                FaultKind::ValveFlow {
                    cylinder: 3,
                    fraction: 0.5,
                },
            ),
        };
        let fault = Fault {
            start_s: self.time(),
            duration_s: Some(duration),
            kind,
        };
        self.machine.inject(&fault)?;
        self.injected.push(fault.clone());
        Ok(fault)
    }

    /// The session so far as a scenario: the loaded scenario with its robot and hydraulics paths
    /// made absolute, its operator the recorded commands as segments (one per run of equal
    /// commands, each a whole number of intervals), and its faults followed by the injected ones.
    ///
    /// # Errors
    /// Nothing recorded yet, or controller settings switched during the session (a scenario
    /// holds one setting; the error names the time of the first switch).
    pub fn scenario(&self) -> Result<Scenario> {
        if let Some(t) = self.stopped_at {
            return Err(Error::Save(format!(
                "the emergency stop was pressed at t = {t:.2} s and a scenario cannot hold one; restart, then drive and save"
            )));
        }
        if let Some(t) = self.changed_at {
            return Err(Error::Save(format!(
                "the controller settings were switched at t = {t:.2} s and a scenario holds one setting; restart, set the switches, then drive and save"
            )));
        }
        if self.commands.is_empty() {
            return Err(Error::Save("nothing recorded yet".into()));
        }
        let h = self.control_interval();
        let mut segments: Vec<(usize, [f64; 3])> = Vec::new();
        for c in &self.commands {
            match segments.last_mut() {
                Some((n, v)) if v == c => *n += 1,
                _ => segments.push((1, *c)),
            }
        }
        let mut scenario = self.setup.scenario.clone();
        scenario.name = format!("{}_operator", scenario.name);
        scenario.description = format!(
            "An operator session of {} s on scenario {}, recorded by `cargo xtask operator`",
            self.commands.len() as f64 * h,
            self.setup.scenario.name
        );
        let absolute = |p: &Path| {
            let joined = self.base.join(p);
            joined.canonicalize().unwrap_or(joined)
        };
        scenario.robot = absolute(&scenario.robot);
        scenario.hydraulics = absolute(&scenario.hydraulics);
        scenario.operator = OperatorScript::Segments(
            segments
                .into_iter()
                .map(|(n, velocity)| Segment {
                    duration_s: n as f64 * h,
                    velocity,
                })
                .collect(),
        );
        scenario.faults.extend(self.injected.iter().cloned());
        Ok(scenario)
    }

    /// Writes [`Session::scenario`] as `dir/name.ron` (the folder created if needed) and returns
    /// the path. `name` is checked as the protocol checks it.
    ///
    /// # Errors
    /// As [`Session::scenario`], a bad name, or the file cannot be written.
    pub fn save(&self, dir: &Path, name: &str) -> Result<PathBuf> {
        ClientMessage::Save { name: name.into() }
            .validate()
            .map_err(|e| Error::Save(e.to_string()))?;
        let scenario = self.scenario()?;
        let text = ron::ser::to_string_pretty(&scenario, ron::ser::PrettyConfig::default())
            .map_err(|e| Error::Save(format!("the scenario could not be written as RON: {e}")))?;
        std::fs::create_dir_all(dir).map_err(|source| Error::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = dir.join(format!("{name}.ron"));
        let header = format!(
            "// {}\n// Replay: cargo xtask square --scenario {}\n",
            scenario.description,
            path.display()
        );
        std::fs::write(&path, header + &text).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        Ok(path)
    }
}

fn on_off(enabled: bool) -> &'static str {
    if enabled { "on" } else { "off" }
}
