//! The machine at a glance: its reachable workspace (the cylinder box sampled), the linkage
//! margins, the gravity-holding cylinder forces over the box (`arm_dynamics::GravityEnvelope`)
//! and a square traced from the home pose with the thesis's null-space weights (section 4.2).
//!
//! [`run`] computes everything; [`Workspace::report`] is the serializable summary (SI units:
//! m, rad, N, Pa).

use arm_dynamics::{Dynamics, GravityEnvelope};
use arm_kinematics::workspace::{
    SolveOptions, SquareTrace, WorkspaceSample, sample_box, trace_square,
};
use arm_kinematics::{LinkageMargins, Robot, Skeleton};
use nalgebra::Vector4;
use serde::Serialize;

use crate::{Error, Result};

/// Points per side of the traced square (the square has 4 times as many points, plus one).
pub const SQUARE_POINTS_PER_SIDE: usize = 50;

/// The null-space weights of the thesis's square (cylinders 1 and 2 penalised, section 4.2).
pub const SQUARE_WEIGHTS: [f64; 4] = [100.0, 100.0, 1.0, 1.0];

/// Most samples per cylinder stroke of the gravity envelope (9^4 configurations).
pub const ENVELOPE_PER_AXIS: usize = 9;

/// The study's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Samples per cylinder stroke (the box has n^4 configurations; at least 2).
    pub per_axis: usize,
    /// Side of the square traced from the home pose \[m\].
    pub square_side_m: f64,
    /// Cap-side piston area for the pressure equivalents of the forces \[m^2\].
    pub cap_area_m2: f64,
    /// Rod-side annulus area for the pressure equivalents of the forces \[m^2\].
    pub rod_area_m2: f64,
}

/// One pose the arm is drawn in.
#[derive(Debug, Clone, PartialEq)]
pub struct Pose {
    /// What the pose is ("home", "highest", ...).
    pub label: &'static str,
    /// Its joint angles \[rad\].
    pub joints: Vector4<f64>,
    /// The arm's points in XZ at those angles.
    pub skeleton: Skeleton,
}

/// Everything the study computed (SI units).
#[derive(Debug, Clone)]
pub struct Workspace {
    /// The robot's name.
    pub machine: String,
    /// Every sampled configuration of the cylinder box.
    pub samples: Vec<WorkspaceSample>,
    /// The linkage's margins over the box.
    pub margins: LinkageMargins,
    /// The home lengths \[m\].
    pub home_lengths: Vector4<f64>,
    /// The home joint angles \[rad\].
    pub home_joints: Vector4<f64>,
    /// The home pose (x, z, pitch) \[m, m, rad\].
    pub home_pose: [f64; 3],
    /// The square traced from the home pose.
    pub square: SquareTrace,
    /// The distance along the square at each of its poses \[m\].
    pub square_distance_m: Vec<f64>,
    /// The gravity-holding cylinder forces at each pose of the square \[N\] (> 0 pushes).
    pub square_forces_n: Vec<Vector4<f64>>,
    /// The gravity-holding forces' extremes over the box.
    pub envelope: GravityEnvelope,
    /// The poses to draw: home and three extremes of the samples.
    pub poses: Vec<Pose>,
    /// The settings it ran with.
    pub settings: Settings,
}

/// Runs the study on `robot`.
///
/// # Errors
/// [`Error::Invalid`] for a bad setting; the kinematics' and dynamics' errors, the square's
/// as [`Error::Square`] (where it leaves the reachable set).
pub fn run(robot: &Robot, settings: &Settings) -> Result<Workspace> {
    for (field, value) in [
        ("square_side_m", settings.square_side_m),
        ("cap_area_m2", settings.cap_area_m2),
        ("rod_area_m2", settings.rod_area_m2),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(Error::Invalid {
                field: field.to_owned(),
                value,
                expected: "a positive number".to_owned(),
            });
        }
    }
    let samples = sample_box(robot, settings.per_axis)?;
    let margins = robot.linkage_margins()?;
    let home_lengths = robot.home_lengths();
    let home = robot.evaluate(&home_lengths)?;
    let options = SolveOptions {
        weights: Vector4::from_column_slice(&SQUARE_WEIGHTS),
        ..SolveOptions::default()
    };
    let square = trace_square(
        robot,
        &home_lengths,
        settings.square_side_m,
        SQUARE_POINTS_PER_SIDE,
        &options,
    )
    .map_err(|source| Error::Square {
        side_m: settings.square_side_m,
        source,
    })?;
    let dynamics = Dynamics::new(robot);
    let envelope = dynamics.gravity_envelope(settings.per_axis.min(ENVELOPE_PER_AXIS))?;
    let mut square_distance_m = vec![0.0];
    for w in square.poses.windows(2) {
        let last = square_distance_m.last().copied().unwrap_or(0.0);
        square_distance_m
            .push(last + ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt());
    }
    let mut square_forces_n = Vec::with_capacity(square.lengths.len());
    for lengths in &square.lengths {
        square_forces_n.push(dynamics.gravity_cylinder_forces(lengths)?);
    }
    let pick = |key: &dyn Fn(&WorkspaceSample) -> f64| {
        samples
            .iter()
            .max_by(|a, b| key(a).total_cmp(&key(b)))
            .map_or(home.joints, |s| s.joints)
    };
    let mut poses = Vec::with_capacity(4);
    for (label, joints) in [
        ("home", home.joints),
        ("farthest forward", pick(&|s| s.pose.x)),
        ("highest", pick(&|s| s.pose.y)),
        ("lowest", pick(&|s| -s.pose.y)),
    ] {
        let skeleton = robot.skeleton(&joints)?;
        poses.push(Pose {
            label,
            joints,
            skeleton,
        });
    }
    Ok(Workspace {
        machine: robot.name().to_owned(),
        samples,
        margins,
        home_lengths,
        home_joints: home.joints,
        home_pose: [home.pose.x, home.pose.y, home.pose.z],
        square,
        square_distance_m,
        square_forces_n,
        envelope,
        poses,
        settings: *settings,
    })
}

impl Workspace {
    /// The farthest forward tool position over the samples \[m\].
    pub fn reach_forward_m(&self) -> f64 {
        self.samples
            .iter()
            .map(|s| s.pose.x)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The lowest and highest tool position over the samples \[m\].
    pub fn tool_height_range_m(&self) -> [f64; 2] {
        let (lo, hi) = self
            .samples
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
                (a.min(s.pose.y), b.max(s.pose.y))
            });
        [lo, hi]
    }

    /// The serializable summary.
    pub fn report(&self, robot: &Robot) -> Report {
        let m = &self.margins;
        let areas = (self.settings.cap_area_m2, self.settings.rod_area_m2);
        let at = |force: f64, lengths: &Vector4<f64>| (force > 0.0).then(|| array(lengths));
        Report {
            machine: self.machine.clone(),
            samples: self.samples.len(),
            reach_forward_m: self.reach_forward_m(),
            tool_height_range_m: self.tool_height_range_m(),
            cylinder_min_m: array(&robot.cylinder_min()),
            cylinder_max_m: array(&robot.cylinder_max()),
            joint_range_rad: m.joint_range.map(|(lo, hi)| [lo, hi]),
            smallest_linkage_angle_rad: m.min_angle,
            tool_linkage_margins_rad: ToolMargins {
                cylinder_triangle: m.tool.cylinder,
                theta1: m.tool.theta1,
                beta1: m.tool.beta1,
                beta2: m.tool.beta2,
                rocker_transmission: m.tool.rocker_transmission,
                tool_transmission: m.tool.tool_transmission,
            },
            gravity_holding_forces: (0..4)
                .map(|i| {
                    let (push, push_at) = self.envelope.max_compression[i];
                    let (pull, pull_at) = self.envelope.max_tension[i];
                    CylinderForces {
                        cylinder: i + 1,
                        max_push_n: push,
                        max_push_at_lengths_m: at(push, &push_at),
                        cap_side_pressure_pa: push / areas.0,
                        max_pull_n: pull,
                        max_pull_at_lengths_m: at(pull, &pull_at),
                        rod_side_pressure_pa: pull / areas.1,
                    }
                })
                .collect(),
            gravity_envelope_samples: self.envelope.samples,
            pressure_areas_m2: Areas {
                cap: areas.0,
                rod: areas.1,
            },
            home: Home {
                lengths_m: array(&self.home_lengths),
                joints_rad: array(&self.home_joints),
                pose: ToolPose {
                    x_m: self.home_pose[0],
                    z_m: self.home_pose[1],
                    pitch_rad: Some(self.home_pose[2]),
                },
            },
            square: Square {
                side_m: self.settings.square_side_m,
                start: "home pose, lower-left corner, counter-clockwise",
                null_space_weights: SQUARE_WEIGHTS,
                min_stroke_margin_m: array(&self.square.min_margin),
            },
            poses_drawn: self
                .poses
                .iter()
                .map(|p| DrawnPose {
                    label: p.label,
                    joints_rad: array(&p.joints),
                    tool_pose: ToolPose {
                        x_m: p.skeleton.tool_point.x,
                        z_m: p.skeleton.tool_point.y,
                        pitch_rad: None,
                    },
                })
                .collect(),
        }
    }
}

fn array(v: &Vector4<f64>) -> [f64; 4] {
    [v[0], v[1], v[2], v[3]]
}

/// The study's summary (SI units; `workspace.json` of `cargo xtask workspace`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// The robot's name.
    pub machine: String,
    /// Configurations sampled.
    pub samples: usize,
    /// The farthest forward tool position \[m\].
    pub reach_forward_m: f64,
    /// The lowest and highest tool position \[m\].
    pub tool_height_range_m: [f64; 2],
    /// The cylinders' shortest lengths \[m\].
    pub cylinder_min_m: [f64; 4],
    /// The cylinders' longest lengths \[m\].
    pub cylinder_max_m: [f64; 4],
    /// Each joint's range over the box \[rad\].
    pub joint_range_rad: [[f64; 2]; 4],
    /// Per cylinder, the smallest distance of a linkage angle from 0 or pi \[rad\].
    pub smallest_linkage_angle_rad: [f64; 4],
    /// The tool four-bar's margins \[rad\].
    pub tool_linkage_margins_rad: ToolMargins,
    /// Per cylinder, the gravity-holding forces' extremes over the box.
    pub gravity_holding_forces: Vec<CylinderForces>,
    /// Configurations of the gravity envelope.
    pub gravity_envelope_samples: usize,
    /// The areas of the pressure equivalents.
    pub pressure_areas_m2: Areas,
    /// The home configuration.
    pub home: Home,
    /// The square traced from it.
    pub square: Square,
    /// The poses drawn.
    pub poses_drawn: Vec<DrawnPose>,
}

/// The tool four-bar's margins from 0 or pi \[rad\] (`arm_kinematics::ToolMargins`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ToolMargins {
    /// The cylinder triangle's angle at the rocker pivot.
    pub cylinder_triangle: f64,
    /// theta_1 (eq 3.42).
    pub theta1: f64,
    /// beta_1 (eq 3.44).
    pub beta1: f64,
    /// beta_2 (eq 3.45).
    pub beta2: f64,
    /// Between rocker and connecting link.
    pub rocker_transmission: f64,
    /// Between connecting link and tool lever.
    pub tool_transmission: f64,
}

/// One cylinder's gravity-holding forces over the box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CylinderForces {
    /// The cylinder, from 1.
    pub cylinder: usize,
    /// The largest push \[N\] (0 if it never pushes).
    pub max_push_n: f64,
    /// Where (none if it never pushes) \[m\].
    pub max_push_at_lengths_m: Option<[f64; 4]>,
    /// The push over the cap-side area \[Pa\].
    pub cap_side_pressure_pa: f64,
    /// The largest pull, positive \[N\] (0 if it never pulls).
    pub max_pull_n: f64,
    /// Where (none if it never pulls) \[m\].
    pub max_pull_at_lengths_m: Option<[f64; 4]>,
    /// The pull over the rod-side area \[Pa\].
    pub rod_side_pressure_pa: f64,
}

/// The piston areas of the pressure equivalents \[m^2\].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Areas {
    /// Cap side.
    pub cap: f64,
    /// Rod side.
    pub rod: f64,
}

/// A tool position, and the pitch where it is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ToolPose {
    /// x \[m\].
    pub x_m: f64,
    /// z \[m\].
    pub z_m: f64,
    /// The pitch \[rad\].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pitch_rad: Option<f64>,
}

/// The home configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Home {
    /// Its cylinder lengths \[m\].
    pub lengths_m: [f64; 4],
    /// Its joint angles \[rad\].
    pub joints_rad: [f64; 4],
    /// Its tool pose.
    pub pose: ToolPose,
}

/// The square traced from the home pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Square {
    /// Its side \[m\].
    pub side_m: f64,
    /// Where and which way it starts.
    pub start: &'static str,
    /// The null-space weights of the trace.
    pub null_space_weights: [f64; 4],
    /// Per cylinder, the smallest distance to a stroke end along it \[m\].
    pub min_stroke_margin_m: [f64; 4],
}

/// One pose drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DrawnPose {
    /// What it is.
    pub label: &'static str,
    /// Its joint angles \[rad\].
    pub joints_rad: [f64; 4],
    /// Its tool position.
    pub tool_pose: ToolPose,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The summary agrees with the robot it ran on: 3^4 samples, the home pose the robot's own,
    /// the square closed (its last pose its first) and inside the strokes, each distance the
    /// sum of the steps before it, and the forces along it the dynamics' at those lengths.
    #[test]
    fn the_summary_matches_the_robot() -> Result<()> {
        let robot = Robot::default_machine();
        let settings = Settings {
            per_axis: 3,
            square_side_m: 0.5,
            cap_area_m2: 1.963e-3,
            rod_area_m2: 1.348e-3,
        };
        let w = run(&robot, &settings)?;
        let report = w.report(&robot);
        assert_eq!(report.samples, 81);
        let home = robot.evaluate(&robot.home_lengths())?;
        assert_eq!(report.home.pose.x_m, home.pose.x);
        let points = w.square.poses.len();
        assert_eq!(points, 4 * SQUARE_POINTS_PER_SIDE + 1);
        let (first, last) = (w.square.poses[0], w.square.poses[points - 1]);
        assert!((first - last).norm() < 1e-6, "{first} {last}");
        assert!(report.square.min_stroke_margin_m.iter().all(|m| *m > 0.0));
        let perimeter = w.square_distance_m[points - 1];
        assert!((perimeter - 2.0).abs() < 1e-3, "{perimeter}");
        let dynamics = Dynamics::new(&robot);
        let f = dynamics.gravity_cylinder_forces(&w.square.lengths[7])?;
        assert_eq!(f, w.square_forces_n[7]);
        for c in &report.gravity_holding_forces {
            assert_eq!(c.cap_side_pressure_pa, c.max_push_n / settings.cap_area_m2);
        }
        let bad = Settings {
            square_side_m: f64::NAN,
            ..settings
        };
        let e = run(&robot, &bad).expect_err("a NaN side").to_string();
        assert!(e.contains("square_side_m"), "{e}");
        Ok(())
    }
}
