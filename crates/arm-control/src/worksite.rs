//! The work-site functions a demolition robot needs beyond the thesis, configured together in
//! [`Worksite`] (`ControllerConfig::worksite`; everything off by default, so a settings file
//! without the field runs the thesis's controller unchanged):
//! - the tool's mass read off the cylinder pressures ([`crate::payload`]);
//! - **virtual walls** ([`Wall`]): no-go regions in the arm's plane (x, z), half-planes and
//!   convex polygons, that bound the tool point and every link of the arm (the segments between
//!   the joints, so the boom cannot hit a ceiling either). In the IK each wall is a velocity
//!   damper over a braking time, as the cartesian box is: with `d` the clearance of the link's
//!   point nearest the wall and `n` the unit direction away from it,
//!   `n^T J_p(L) L_dot >= -(d - d_margin) / T_b` ([`wall_rows`]); the supervisor's check
//!   ([`crate::wall_check`]) stops the arm where a point is past a wall by more than
//!   `wall_stop_depth_m`;
//! - the **tipping guard** ([`TippingGuard`]): the machine's tipping margin (arm-kinematics'
//!   balance, with the estimated payload at the tool point) as the same kind of row,
//!   `-d margin/dL L_dot <= (margin - margin_min) / T_b`: a reach-out slows down as the margin
//!   falls towards its floor and stops at it, while motions that raise the margin stay free.

use arm_kinematics::Robot;
use ik_qp::ExtraRow;
use nalgebra::{Matrix2x4, Vector2, Vector4};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::payload::ToolMassSettings;

/// Most walls a configuration may hold.
pub const MAX_WALLS: usize = 16;
/// Most corners of a polygon wall.
pub const MAX_CORNERS: usize = 16;

/// A no-go region in the arm's plane (x forward, z up, the base frame) \[m\].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Wall {
    /// Everything on the far side of a line: the allowed side is where `normal` points from
    /// `point` (the ground: `point: (0, 0), normal: (0, 1)`; a ceiling at 2 m:
    /// `point: (0, 2), normal: (0, -1)`).
    HalfPlane {
        /// A point on the wall's line \[m\].
        point: [f64; 2],
        /// The wall's normal, into the allowed side (any length > 0).
        normal: [f64; 2],
    },
    /// The inside of a convex polygon (its corners in order, either sense; 3 to
    /// [`MAX_CORNERS`]): a block, the machine's own body or tracks.
    Polygon {
        /// The corners \[m\].
        corners: Vec<[f64; 2]>,
    },
}

/// The tipping guard's settings (`Worksite::tipping_guard`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TippingGuard {
    /// The smallest tipping margin motions may bring the machine to \[m\]. Default 0.1 m.
    pub min_margin_m: f64,
    /// The braking time over which the remaining margin becomes a rate bound \[s\]. Default 0.5 s.
    pub braking_time_s: f64,
    /// The payload at the tool point assumed without the tool-mass estimator \[kg\]. Default 0.
    pub payload_kg: f64,
}

impl Default for TippingGuard {
    fn default() -> Self {
        Self {
            min_margin_m: 0.1,
            braking_time_s: 0.5,
            payload_kg: 0.0,
        }
    }
}

/// The work-site functions (see the module docs). Default: all off.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Worksite {
    /// The tool-mass estimator from the chamber pressures (`None`: off; the controller uses
    /// the masses of its settings).
    pub tool_mass: Option<ToolMassSettings>,
    /// The virtual walls (at most [`MAX_WALLS`]). Default: none.
    pub walls: Vec<Wall>,
    /// The clearance the IK keeps from every wall \[m\]. Default 0.02 m.
    pub wall_margin_m: f64,
    /// The braking time of the walls' velocity dampers \[s\]. Default 0.4 s (about three valve
    /// time constants: the lagging hydraulics stop before the wall).
    pub wall_braking_time_s: f64,
    /// Walls farther than this from a link are left out of the IK \[m\]. Default 1 m.
    pub wall_activation_m: f64,
    /// The supervisor stops the arm where a point is past a wall by more than this \[m\].
    /// Default 0.01 m.
    pub wall_stop_depth_m: f64,
    /// The tipping guard (`None`: off).
    pub tipping_guard: Option<TippingGuard>,
}

impl Default for Worksite {
    fn default() -> Self {
        Self {
            tool_mass: None,
            walls: Vec::new(),
            wall_margin_m: 0.02,
            wall_braking_time_s: 0.4,
            wall_activation_m: 1.0,
            wall_stop_depth_m: 0.01,
            tipping_guard: None,
        }
    }
}

fn finite_in(field: &str, v: f64, low: f64, high: f64) -> Result<()> {
    if v.is_finite() && v >= low && v <= high {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            v,
            format!("between {low} and {high}"),
        ))
    }
}

impl Worksite {
    /// Whether any function adds rows to the IK (walls or the tipping guard).
    pub fn constrains(&self) -> bool {
        !self.walls.is_empty() || self.tipping_guard.is_some()
    }

    /// Checks every value; the error names the field (`worksite.<field>`).
    pub fn validate(&self) -> Result<()> {
        if let Some(settings) = &self.tool_mass {
            settings.validate().map_err(|e| Error::Invalid {
                field: "worksite.tool_mass".into(),
                value: f64::NAN,
                expected: e.to_string(),
            })?;
        }
        if self.walls.len() > MAX_WALLS {
            return Err(Error::invalid(
                "worksite.walls",
                self.walls.len() as f64,
                format!("at most {MAX_WALLS} walls"),
            ));
        }
        finite_in("worksite.wall_margin_m", self.wall_margin_m, 0.0, 1.0)?;
        finite_in(
            "worksite.wall_braking_time_s",
            self.wall_braking_time_s,
            1e-3,
            10.0,
        )?;
        finite_in(
            "worksite.wall_activation_m",
            self.wall_activation_m,
            0.0,
            100.0,
        )?;
        finite_in(
            "worksite.wall_stop_depth_m",
            self.wall_stop_depth_m,
            0.0,
            1.0,
        )?;
        for (i, wall) in self.walls.iter().enumerate() {
            wall.validate(&format!("worksite.walls[{i}]"))?;
        }
        if let Some(g) = &self.tipping_guard {
            finite_in(
                "worksite.tipping_guard.min_margin_m",
                g.min_margin_m,
                -10.0,
                10.0,
            )?;
            finite_in(
                "worksite.tipping_guard.braking_time_s",
                g.braking_time_s,
                1e-3,
                10.0,
            )?;
            finite_in("worksite.tipping_guard.payload_kg", g.payload_kg, 0.0, 1e5)?;
        }
        Ok(())
    }
}

impl Wall {
    /// Checks the wall; the error names `field`.
    pub fn validate(&self, field: &str) -> Result<()> {
        let finite = |name: &str, p: &[f64; 2]| -> Result<()> {
            for (k, v) in p.iter().enumerate() {
                if !v.is_finite() || v.abs() > 1e4 {
                    return Err(Error::invalid(
                        format!("{field}.{name}[{k}]"),
                        *v,
                        "a finite coordinate within 10 km",
                    ));
                }
            }
            Ok(())
        };
        match self {
            Wall::HalfPlane { point, normal } => {
                finite("point", point)?;
                finite("normal", normal)?;
                if normal[0].hypot(normal[1]) < 1e-9 {
                    return Err(Error::invalid(
                        format!("{field}.normal"),
                        normal[0].hypot(normal[1]),
                        "a normal of length > 0",
                    ));
                }
            }
            Wall::Polygon { corners } => {
                if !(3..=MAX_CORNERS).contains(&corners.len()) {
                    return Err(Error::invalid(
                        format!("{field}.corners"),
                        corners.len() as f64,
                        format!("3 to {MAX_CORNERS} corners"),
                    ));
                }
                for (k, c) in corners.iter().enumerate() {
                    finite(&format!("corners[{k}]"), c)?;
                }
                // Convex and not degenerate: every turn the same sense.
                let n = corners.len();
                let mut sense = 0.0;
                for k in 0..n {
                    let (a, b, c) = (corners[k], corners[(k + 1) % n], corners[(k + 2) % n]);
                    let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
                    if cross.abs() < 1e-12 || (sense != 0.0 && cross.signum() != sense) {
                        return Err(Error::invalid(
                            format!("{field}.corners[{}]", (k + 1) % n),
                            cross,
                            "the corners of a convex polygon in order",
                        ));
                    }
                    sense = cross.signum();
                }
            }
        }
        Ok(())
    }

    /// The clearance of point `p` \[m\]: its distance from the region, negative inside (the
    /// depth to the nearest edge), and the unit direction that increases it.
    pub fn point_clearance(&self, p: Vector2<f64>) -> (f64, Vector2<f64>) {
        match self {
            Wall::HalfPlane { point, normal } => {
                let n = Vector2::from(*normal).normalize();
                (n.dot(&(p - Vector2::from(*point))), n)
            }
            Wall::Polygon { corners } => {
                let n = corners.len();
                let area2: f64 = (0..n)
                    .map(|k| {
                        let (a, b) = (corners[k], corners[(k + 1) % n]);
                        a[0] * b[1] - b[0] * a[1]
                    })
                    .sum();
                let sense = area2.signum();
                // Outward normals; the largest edge distance is the depth inside.
                let mut inside = true;
                let mut deepest = (f64::NEG_INFINITY, Vector2::zeros());
                let mut nearest = (f64::INFINITY, Vector2::zeros());
                for k in 0..n {
                    let a = Vector2::from(corners[k]);
                    let b = Vector2::from(corners[(k + 1) % n]);
                    let e = b - a;
                    let outward = Vector2::new(e.y * sense, -e.x * sense).normalize();
                    let d = outward.dot(&(p - a));
                    if d > 0.0 {
                        inside = false;
                    }
                    if d > deepest.0 {
                        deepest = (d, outward);
                    }
                    let t = ((p - a).dot(&e) / e.dot(&e)).clamp(0.0, 1.0);
                    let q = a + e * t;
                    let distance = (p - q).norm();
                    if distance < nearest.0 {
                        let direction = if distance > 1e-12 {
                            (p - q) / distance
                        } else {
                            outward
                        };
                        nearest = (distance, direction);
                    }
                }
                if inside { deepest } else { nearest }
            }
        }
    }

    /// The clearance of the segment from `a` to `b` \[m\] (negative: it crosses the region),
    /// the fraction along it of its point nearest the region, and the unit direction that
    /// increases the clearance.
    pub fn segment_clearance(&self, a: Vector2<f64>, b: Vector2<f64>) -> (f64, f64, Vector2<f64>) {
        match self {
            Wall::HalfPlane { .. } => {
                let (da, na) = self.point_clearance(a);
                let (db, _) = self.point_clearance(b);
                if da <= db {
                    (da, 0.0, na)
                } else {
                    (db, 1.0, na)
                }
            }
            Wall::Polygon { .. } => {
                // The clearance is convex along the segment (distance to a convex set, and the
                // depth inside it, are convex): a golden-section search finds its minimum.
                let f = |t: f64| self.point_clearance(a + (b - a) * t).0;
                let (mut lo, mut hi) = (0.0f64, 1.0f64);
                let ratio = 0.618_033_988_749_895;
                let mut x1 = hi - ratio * (hi - lo);
                let mut x2 = lo + ratio * (hi - lo);
                let (mut f1, mut f2) = (f(x1), f(x2));
                for _ in 0..40 {
                    if f1 <= f2 {
                        hi = x2;
                        x2 = x1;
                        f2 = f1;
                        x1 = hi - ratio * (hi - lo);
                        f1 = f(x1);
                    } else {
                        lo = x1;
                        x1 = x2;
                        f1 = f2;
                        x2 = lo + ratio * (hi - lo);
                        f2 = f(x2);
                    }
                }
                let mut best = 0.5 * (lo + hi);
                for t in [0.0, 1.0] {
                    if f(t) < f(best) {
                        best = t;
                    }
                }
                let (d, n) = self.point_clearance(a + (b - a) * best);
                (d, best, n)
            }
        }
    }
}

/// The arm's five points in its plane and their Jacobians (see [`arm_points`]).
pub type ArmPoints = ([Vector2<f64>; 5], [Matrix2x4<f64>; 5]);

/// The joints' positions in the arm's plane: index 0 is joint 1 (fixed to the base), 1 to 3
/// joints 2 to 4, 4 the tool point \[m\]; and d(x, z)/dL of each (the base's zero).
///
/// # Errors
/// As `Robot::joints_and_xi`.
pub fn arm_points(
    robot: &Robot,
    lengths: &Vector4<f64>,
) -> std::result::Result<ArmPoints, arm_kinematics::Error> {
    let (joints, xi) = robot.joints_and_xi(lengths)?;
    let frames = robot.frames(&joints);
    let mut points = [Vector2::zeros(); 5];
    let mut jacobians = [Matrix2x4::zeros(); 5];
    for k in 0..5 {
        let o = frames[k].fixed_view::<3, 1>(0, 3).into_owned();
        points[k] = Vector2::new(o.x, o.z);
        if k > 0 {
            let j = Robot::point_jacobian(&frames, &o, k);
            let rows = Matrix2x4::from_fn(|r, c| j[(if r == 0 { 0 } else { 2 }, c)]);
            jacobians[k] = rows * xi;
        }
    }
    Ok((points, jacobians))
}

/// The smallest clearance of the arm (the four links, the tool point at the end of the
/// last) from `walls` at `lengths` \[m\], with the wall's index (`None` without walls or where
/// the kinematics fails).
pub fn clearance(walls: &[Wall], robot: &Robot, lengths: &Vector4<f64>) -> Option<(f64, usize)> {
    let (points, _) = arm_points(robot, lengths).ok()?;
    let mut best: Option<(f64, usize)> = None;
    for (w, wall) in walls.iter().enumerate() {
        for link in 0..4 {
            let (d, _, _) = wall.segment_clearance(points[link], points[link + 1]);
            if best.is_none_or(|(b, _)| d < b) {
                best = Some((d, w));
            }
        }
    }
    best
}

/// Writes the walls' IK rows at `lengths` into `rows` (the most urgent first) and returns
/// how many: for every wall and link within `activation` \[m\], the link's point nearest the
/// wall at fraction t moves at `J_p L_dot` with `J_p = (1 - t) J_a + t J_b`, and
/// `-(n^T J_p) L_dot <= (d - margin) / braking` keeps it off the wall.
pub fn wall_rows(
    settings: &Worksite,
    robot: &Robot,
    lengths: &Vector4<f64>,
    rows: &mut [ExtraRow],
) -> usize {
    let Ok((points, jacobians)) = arm_points(robot, lengths) else {
        return 0;
    };
    let mut count = 0;
    for wall in &settings.walls {
        for link in 0..4 {
            let (d, t, n) = wall.segment_clearance(points[link], points[link + 1]);
            if d > settings.wall_activation_m {
                continue;
            }
            let jacobian = jacobians[link] * (1.0 - t) + jacobians[link + 1] * t;
            let row = ExtraRow {
                row: -(jacobian.transpose() * n),
                bound: (d - settings.wall_margin_m) / settings.wall_braking_time_s,
            };
            if row.row.norm() < 1e-12 {
                continue; // the base's point: nothing moves it.
            }
            // Keep the most urgent (smallest bound) when there are more than fit.
            if count < rows.len() {
                rows[count] = row;
                count += 1;
            } else if let Some(worst) =
                (0..count).max_by(|&a, &b| rows[a].bound.total_cmp(&rows[b].bound))
                && rows[worst].bound > row.bound
            {
                rows[worst] = row;
            }
        }
    }
    count
}

/// The tipping guard's row at `lengths` with `payload` \[kg\] at the tool point (`None` where
/// the balance is not defined) and the margin now \[m\]:
/// `-(d margin/dL) L_dot <= (margin - margin_min) / T_b`, d margin/dL by central differences
/// of arm-kinematics' margin (exact to rounding inside an edge's region, and right across the
/// switch of nearest edge).
pub fn tipping_row(
    guard: &TippingGuard,
    robot: &Robot,
    lengths: &Vector4<f64>,
    payload: f64,
) -> Option<(ExtraRow, f64)> {
    let margin = |l: &Vector4<f64>| {
        robot
            .balance_at_tool_point(l, payload)
            .ok()
            .map(|b| b.margin)
    };
    let m0 = margin(lengths)?;
    let step = 1e-5;
    let mut gradient = Vector4::zeros();
    for i in 0..4 {
        let mut plus = *lengths;
        let mut minus = *lengths;
        plus[i] += step;
        minus[i] -= step;
        gradient[i] = (margin(&plus)? - margin(&minus)?) / (2.0 * step);
    }
    Some((
        ExtraRow {
            row: -gradient,
            bound: (m0 - guard.min_margin_m) / guard.braking_time_s,
        },
        m0,
    ))
}
