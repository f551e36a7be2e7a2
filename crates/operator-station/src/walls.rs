//! The station's share of the virtual walls (arm-control's `worksite`): the walls in force as
//! the frames carry them, the arm's clearance from them, the supervisor's wall-crossing stop,
//! and the operator's "wall at tool".
//!
//! **Wall at tool** ([`SiteWalls::wall_at_tool`]): a half-plane across the tool's direction of
//! travel, just ahead of the tool point. The direction is the last non-zero x/z command of the
//! operator, in the base frame (a tool-frame command turned by the tool's pitch), so a wall
//! pressed while driving, or after letting go, stands across the way the operator was driving:
//! drive up to the edge of what may be touched and press. CHOICE: the command, not the tool's
//! measured motion: a tool held by the controller, or pressed against another wall, wanders by
//! up to 0.03 m/s (its true velocity averaged over 0.1 s, under the noisy scenario's sensor
//! noise), which would turn a direction taken from the motion at random; and a tool sliding
//! along a wall moves along it while the operator pushes into it. The wall's
//! line is `wall_margin_m + PLACE_EXTRA_M + v * wall_braking_time_s` ahead of the tool, with `v`
//! its speed along that direction: the IK's wall rows then allow the tool's present speed at the
//! start and brake it to rest at the IK's margin (20 mm by default) off the wall, 10 mm past
//! where it was at rest, 10 + 40 mm at full stick (0.1 m/s, 0.4 s). The normal points back along
//! the travel. It is refused, with one line, before the tool has moved, with the most walls a
//! controller holds, or where any link of the arm would be nearer the new wall than the IK's
//! margin (a wall placed while driving back toward the machine would cut its own boom): placing
//! a wall never creates a crossing.

use nalgebra::{Vector2, Vector4};
use sim_harness::arm_control::supervisor::{Event, EventDetail, StopReason};
use sim_harness::arm_control::worksite::{MAX_WALLS, Wall, Worksite, clearance};
use sim_harness::arm_kinematics::Robot;

use crate::protocol::{WallShape, WallView};

/// The time over which the tool's velocity is averaged for its speed toward the wall \[s\].
pub const TRAVEL_AVERAGE_S: f64 = 0.1;
/// The placed wall's distance ahead of the tool beyond the IK's margin, at rest \[m\]: a resting
/// tool's few mm of wander under sensor noise stay on the free side of the margin.
pub const PLACE_EXTRA_M: f64 = 0.01;

/// The walls of a session (see the module docs).
#[derive(Debug, Clone)]
pub struct SiteWalls {
    scenario: Vec<Wall>,
    placed: Vec<Wall>,
    /// The tool's averaged velocity in x/z \[m/s\].
    velocity: Vector2<f64>,
    /// The unit direction of the last non-zero x/z command, in the base frame.
    heading: Option<Vector2<f64>>,
    tool: Vector2<f64>,
    lengths: Vector4<f64>,
    stop: Option<String>,
}

impl SiteWalls {
    /// The walls of a scenario (`worksite.walls`), none placed, the arm at `lengths` \[m\] with
    /// its tool at `tool` (x, z) \[m\].
    pub fn new(scenario: Vec<Wall>, lengths: [f64; 4], tool: [f64; 2]) -> Self {
        Self {
            scenario,
            placed: Vec::new(),
            velocity: Vector2::zeros(),
            heading: None,
            tool: tool.into(),
            lengths: lengths.into(),
            stop: None,
        }
    }

    /// The walls in force: the scenario's, then the placed ones.
    pub fn all(&self) -> Vec<Wall> {
        self.scenario.iter().chain(&self.placed).cloned().collect()
    }

    /// How many walls the operator placed.
    pub fn placed(&self) -> usize {
        self.placed.len()
    }

    /// One interval: the arm's true `lengths` \[m\], tool point `tool` and task velocity
    /// `velocity` (x, z) \[m/s\] over an interval of `h` \[s\], the operator's command in x/z
    /// in the base frame (`commanded` \[m/s\]), the supervisor's `events` and whether it holds
    /// the arm (`safe_stop`).
    pub fn observe(
        &mut self,
        lengths: [f64; 4],
        tool: [f64; 2],
        velocity: [f64; 2],
        h: f64,
        commanded: [f64; 2],
        events: &[Event],
        safe_stop: bool,
    ) {
        self.lengths = lengths.into();
        self.tool = tool.into();
        let a = (h / TRAVEL_AVERAGE_S).min(1.0);
        self.velocity += (Vector2::from(velocity) - self.velocity) * a;
        let commanded = Vector2::from(commanded);
        let n = commanded.norm();
        if n.is_finite() && n > 0.0 {
            self.heading = Some(commanded / n);
        }
        for e in events {
            if let EventDetail::Stop(StopReason::WallCrossed { wall, depth_m }) = e.detail {
                let whose = if wall < self.scenario.len() {
                    "the scenario's"
                } else {
                    "a placed"
                };
                self.stop = Some(format!(
                    "wall stop: the arm {:.1} mm past {whose} wall {wall}",
                    depth_m * 1e3
                ));
            }
        }
        if !safe_stop {
            self.stop = None;
        }
    }

    /// The supervisor's wall-crossing stop while it holds the arm, one line.
    pub fn stop(&self) -> Option<&str> {
        self.stop.as_deref()
    }

    /// The walls as the frames carry them.
    pub fn views(&self) -> Vec<WallView> {
        let view = |placed: bool| {
            move |wall: &Wall| WallView {
                placed,
                shape: WallShape::of(wall),
            }
        };
        let scenario = self.scenario.iter().map(view(false));
        scenario.chain(self.placed.iter().map(view(true))).collect()
    }

    /// The arm's smallest clearance from the walls \[m\] (`None`: no walls).
    pub fn clearance(&self, robot: &Robot) -> Option<f64> {
        if self.scenario.is_empty() && self.placed.is_empty() {
            return None;
        }
        clearance(&self.all(), robot, &self.lengths).map(|(d, _)| d)
    }

    /// The wall at the tool (see the module docs) for the settings `worksite`, not yet placed,
    /// and a line that says where it stands.
    ///
    /// # Errors
    /// One line: the tool has not moved yet, the most walls are set, or the arm would be
    /// nearer the wall than the IK's margin.
    pub fn wall_at_tool(
        &self,
        worksite: &Worksite,
        robot: &Robot,
    ) -> Result<(Wall, String), String> {
        if self.scenario.len() + self.placed.len() >= MAX_WALLS {
            return Err(format!(
                "no wall placed: {MAX_WALLS} walls are set, the most the controller holds; clear the placed walls first"
            ));
        }
        let Some(heading) = self.heading else {
            return Err("no wall placed: drive the tool toward where the wall should stand first (the wall goes across the direction driven last)".into());
        };
        let speed = self.velocity.dot(&heading).max(0.0);
        let ahead = worksite.wall_margin_m + PLACE_EXTRA_M + speed * worksite.wall_braking_time_s;
        let point = self.tool + heading * ahead;
        let wall = Wall::HalfPlane {
            point: point.into(),
            normal: (-heading).into(),
        };
        match clearance(std::slice::from_ref(&wall), robot, &self.lengths) {
            Some((d, _)) if d >= worksite.wall_margin_m => Ok((
                wall,
                format!(
                    "wall placed {:.0} mm ahead of the tool, at x {:.0} mm, z {:.0} mm, across its travel (free side toward ({:.2}, {:.2}))",
                    ahead * 1e3,
                    point.x * 1e3,
                    point.y * 1e3,
                    -heading.x,
                    -heading.y
                ),
            )),
            Some((d, _)) => Err(format!(
                "no wall placed: across the tool's travel {:.0} mm ahead, {} the IK's {:.0} mm margin (a wall must leave the whole arm on its free side)",
                ahead * 1e3,
                if d < 0.0 {
                    format!(
                        "part of the arm would be {:.0} mm past it, inside",
                        -d * 1e3
                    )
                } else {
                    format!("the arm would be {:.0} mm from it, inside", d * 1e3)
                },
                worksite.wall_margin_m * 1e3
            )),
            None => Err("no wall placed: the arm's kinematics failed at its lengths".into()),
        }
    }

    /// Whether the operator's path at `reference` (x, z) \[m\] has come nearer a wall than
    /// `margin` \[m\], where the IK holds the tool: the session then restarts the path at the
    /// tool, as the cartesian box keeps it in the box (pushing into a wall would otherwise run
    /// the path ahead of the held tool until the scenario's error limit ended the session).
    pub fn blocks(&self, reference: [f64; 2], margin: f64) -> bool {
        let p = Vector2::from(reference);
        self.scenario
            .iter()
            .chain(&self.placed)
            .any(|w| w.point_clearance(p).0 < margin)
    }

    /// Adds a placed wall (checked by the caller).
    pub fn push(&mut self, wall: Wall) {
        self.placed.push(wall);
    }

    /// Removes the placed walls; returns how many there were.
    pub fn clear(&mut self) -> usize {
        std::mem::take(&mut self.placed).len()
    }
}
