//! The supervisor's check of the virtual walls ([`crate::worksite::Wall`]): every interval,
//! the arm at the estimated lengths (its four links and the tool point) against every wall; a
//! point past a wall by more than `worksite.wall_stop_depth_m` is a crossing, and the
//! supervisor stops the arm (`StopReason::WallCrossed`). The check latches a crossing until the
//! arm is out again, so after a restart inside a wall (the operator backing out) it does not
//! stop again until the arm crosses anew.

use arm_kinematics::Robot;
use nalgebra::Vector4;

use crate::worksite::{Worksite, clearance};

/// The walls' crossing check (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct WallCheck {
    crossed: bool,
    last_clearance: Option<f64>,
}

impl WallCheck {
    /// The check with nothing crossed.
    pub fn new() -> Self {
        Self::default()
    }

    /// The smallest clearance of the last check \[m\] (`None`: no walls).
    pub fn last_clearance(&self) -> Option<f64> {
        self.last_clearance
    }

    /// Checks the arm at `lengths` \[m\] against the walls of `settings`: `Some((wall,
    /// depth))` at the onset of a crossing deeper than the stop depth, else `None`.
    pub fn check(
        &mut self,
        settings: &Worksite,
        robot: &Robot,
        lengths: &Vector4<f64>,
    ) -> Option<(usize, f64)> {
        let (d, wall) = clearance(&settings.walls, robot, lengths)?;
        self.last_clearance = Some(d);
        let crossing = d < -settings.wall_stop_depth_m;
        let onset = crossing && !self.crossed;
        self.crossed = crossing;
        onset.then_some((wall, -d))
    }
}
