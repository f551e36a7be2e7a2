//! The robot description as it is written in a RON file (`scenarios/robot/*.ron`), with the
//! field-level checks that run right after parsing.
//!
//! Every length is in metres, every angle in radians, masses in kilograms, inertias in kg m^2.
//! Geometric consistency of the linkages over the whole cylinder box (triangles that close, a tool
//! four-bar that never flips) is checked afterwards by [`crate::Robot::from_description`].
//!
//! Angle conventions (see `docs/robot.md` for figures and derivations): the arm works in the XZ
//! plane, x forward from the base, z up. Positive joint angles turn a link *clockwise* in a picture
//! with x to the right and z up (that is, downward; the joint axes are the world +y axis, eq 2.20 with
//! the disabled swing link's alpha = -pi/2). Every linkage angle below is measured in the sense given by
//! the linkage's [`RotationSense`].

use serde::{Deserialize, Serialize};

use crate::Error;

/// Default of [`RobotDescription::gravity`] [m/s^2].
pub const DEFAULT_GRAVITY: f64 = 9.81;

fn default_gravity() -> f64 {
    DEFAULT_GRAVITY
}

/// The whole machine: DH chain, inertial data and the four cylinder linkages.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// A human-readable name for reports and plots.
    pub name: String,
    /// Gravitational acceleration, pointing along -z [m/s^2]. Default 9.81.
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Placement of joint 1 (the boom foot) relative to the ground point on the swing axis.
    pub base: Base,
    /// Links 1 to 4 (boom, arm 2, arm 3, tool holder): exactly four.
    pub links: Vec<Link>,
    /// The tool (for example a breaker) carried rigidly by link 4.
    pub tool: Body,
    /// The cylinder linkages of joints 1 to 4.
    pub linkages: Linkages,
    /// A comfortable configuration in front of the machine, cylinder lengths 1 to 4 \[m\]: the suggested
    /// start of a task (for example the lower-left corner of the square trajectory). Inside the box.
    pub home_lengths: Vec<f64>,
    /// The machine under the arm (tracks, outriggers, power pack): its mass and the polygon it
    /// stands on, for the tipping margin. Default [`Chassis::default`] (files written before it
    /// existed load unchanged).
    #[serde(default)]
    pub chassis: Chassis,
}

/// The machine under the arm, for its balance ([`crate::balance`]): not in the thesis (section
/// 6.2 names the centre of mass as a null-space objective). World frame: x forward from the
/// swing axis, y to the left, z up, origin at the ground point of the swing axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Chassis {
    /// Mass without the arm and the tool \[kg\], >= 0.
    pub mass: f64,
    /// Its centre of mass (x, y, z) \[m\].
    pub center_of_mass: [f64; 3],
    /// The support polygon on the ground (x, y) \[m\]: the convex hull of the tracks' and
    /// outriggers' contact, corners in order (either sense), at least three.
    pub support_polygon: Vec<[f64; 2]>,
}

impl Default for Chassis {
    /// CHOICE (no number in the thesis): a DXR-class carrier of 1200 kg with its centre of mass
    /// 0.3 m behind the swing axis and 0.5 m up, on outriggers spanning 1.9 m fore and aft
    /// (x from -1.0 to 0.9 m) and 1.6 m across (docs/robot.md, "Balance").
    fn default() -> Self {
        Self {
            mass: 1200.0,
            center_of_mass: [-0.3, 0.0, 0.5],
            support_polygon: vec![[-1.0, -0.8], [0.9, -0.8], [0.9, 0.8], [-1.0, 0.8]],
        }
    }
}

impl Chassis {
    fn validate(&self) -> Result<(), Error> {
        non_negative("chassis.mass", self.mass)?;
        for (i, c) in self.center_of_mass.iter().enumerate() {
            finite(&format!("chassis.center_of_mass[{i}]"), *c)?;
        }
        let n = self.support_polygon.len();
        if !(3..=64).contains(&n) {
            return Err(Error::invalid(
                "chassis.support_polygon",
                n,
                "needs 3 to 64 corners",
            ));
        }
        for (i, p) in self.support_polygon.iter().enumerate() {
            finite(&format!("chassis.support_polygon[{i}][0]"), p[0])?;
            finite(&format!("chassis.support_polygon[{i}][1]"), p[1])?;
        }
        // Convex with a positive area: every turn has the sign of the first non-zero one.
        let mut sense = 0.0f64;
        for i in 0..n {
            let (a, b, c) = (
                self.support_polygon[i],
                self.support_polygon[(i + 1) % n],
                self.support_polygon[(i + 2) % n],
            );
            let turn = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
            if turn.abs() <= 1e-12 || (sense != 0.0 && turn.signum() != sense) {
                return Err(Error::invalid(
                    format!("chassis.support_polygon[{}]", (i + 1) % n),
                    format!("({}, {})", b[0], b[1]),
                    "the polygon must be convex, its corners in order, none repeated or on a straight line",
                ));
            }
            sense = turn.signum();
        }
        Ok(())
    }
}

/// The fixed transformation of the disabled swing link (row 1 of Table 2.1 with q_1 = 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Base {
    /// Height of joint 1 above the ground point of the swing axis: DH `d` \[m\], >= 0.
    pub height: f64,
    /// Forward offset of joint 1 from the swing axis: DH `a` \[m\], >= 0. Default 0 (as Table 2.1).
    #[serde(default)]
    pub forward: f64,
}

/// One link: its DH length (`a = r_i`, `theta = q_i`, `d = 0`, `alpha = 0`) and its rigid body.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Link length r_i from joint i to joint i+1 (for link 4: to the tool point) \[m\], > 0.
    pub length: f64,
    /// Mass \[kg\], >= 0.
    pub mass: f64,
    /// Centre of mass \[m\], measured from joint i.
    pub center_of_mass: CenterOfMass,
    /// Moment of inertia about the centre of mass, axis parallel to the joint axes [kg m^2], >= 0.
    /// (For a planar arm with parallel joint axes this is the only entry of the 3 x 3 tensor of eq 2.43
    /// that enters the dynamics.)
    pub inertia: f64,
}

/// A rigid body fixed to link 4 (the tool).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Body {
    /// Mass \[kg\], >= 0.
    pub mass: f64,
    /// Centre of mass \[m\], measured from joint 4 in the frame of link 4.
    pub center_of_mass: CenterOfMass,
    /// Moment of inertia about the centre of mass, axis parallel to the joint axes [kg m^2], >= 0.
    pub inertia: f64,
}

/// A point fixed to a link, in the arm plane, relative to the link's joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CenterOfMass {
    /// Distance along the link line, from joint i towards joint i+1 \[m\].
    pub along: f64,
    /// Perpendicular offset in the arm plane along the link frame's y axis \[m\]; y points downward
    /// (-z) when the link points horizontally forward. Default 0.
    #[serde(default)]
    pub across: f64,
}

/// The sense in which a linkage's angles are measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RotationSense {
    /// Clockwise in the XZ picture (x right, z up): the sense of positive joint angles. For a
    /// triangle linkage, extending the cylinder then rotates the joint clockwise (eq 3.34).
    Clockwise,
    /// Counter-clockwise in the XZ picture: extending the cylinder of a triangle linkage rotates the
    /// joint counter-clockwise, that is, lifts the link (eq 3.36).
    CounterClockwise,
}

impl RotationSense {
    /// +1 for [`RotationSense::Clockwise`], -1 for [`RotationSense::CounterClockwise`].
    #[must_use]
    pub const fn sign(self) -> f64 {
        match self {
            Self::Clockwise => 1.0,
            Self::CounterClockwise => -1.0,
        }
    }
}

/// The linkages of the four joints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Linkages {
    /// Joint 1 (boom): cylinder 1 between the base and the boom.
    pub joint1: TriangleLinkage,
    /// Joint 2: cylinder 2 on the boom, or on the base (the coupled case of eqs 3.38-3.41).
    pub joint2: Joint2Linkage,
    /// Joint 3: cylinder 3 between arm 2 and arm 3.
    pub joint3: TriangleLinkage,
    /// Joint 4: cylinder 4 on arm 3 driving the tool through a four-bar (eqs 3.42-3.47).
    pub joint4: ToolLinkage,
}

/// A cylinder that spans joint i directly (Figure 3.1; eqs 3.33-3.37).
///
/// The triangle has the sides b_i (joint to the cylinder mount on link i-1), c_i (joint to the mount
/// on link i) and the cylinder length L_i opposite the joint angle alpha_b,i. Going around the joint
/// in `sense`: from the backward direction of link i-1 (towards joint i-1; for joint 1 the base's
/// -x axis) by alpha_a,i to side b_i, by alpha_b,i to side c_i, by alpha_c,i to link i. Hence
/// q_i = s (alpha_a + alpha_b + alpha_c - pi), s = +1 clockwise (eq 3.34), -1 counter-clockwise (3.36).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TriangleLinkage {
    /// b_i: joint i to the cylinder mount on link i-1 \[m\], > 0.
    pub b: f64,
    /// c_i: joint i to the cylinder mount on link i \[m\], > 0.
    pub c: f64,
    /// alpha_a,i: fixed angle from the backward direction of link i-1 to side b_i \[rad\].
    pub alpha_a: f64,
    /// alpha_c,i: fixed angle from side c_i to the forward direction of link i \[rad\].
    pub alpha_c: f64,
    /// The sense in which the three angles are measured.
    pub sense: RotationSense,
    /// Shortest cylinder length (fully retracted, pin to pin) \[m\], > 0.
    pub length_min: f64,
    /// Longest cylinder length (fully extended, pin to pin) \[m\], > `length_min`.
    pub length_max: f64,
}

/// The linkage of joint 2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Joint2Linkage {
    /// Cylinder 2 mounted on the boom: an ordinary triangle linkage.
    OnBoom(TriangleLinkage),
    /// Cylinder 2 mounted on the base (Figure 3.2): b_2 and alpha_a,2 depend on q_1.
    OnBase(CoupledLinkage),
}

/// Cylinder 2 mounted on the base (Figure 3.2, eqs 3.38-3.41).
///
/// The base mount B_2 lies at distance a_2 from joint 1 in the fixed direction `a_angle`. With the boom
/// (joint 1 to joint 2, length r_1) at q_1, the triangle (joint 1, joint 2, B_2) gives the variable side
/// b_2 = |J_2 - B_2| (eq 3.38) and the variable angle alpha_a,2 at joint 2 from the backward direction of
/// the boom to b_2 (eq 3.39); then q_2 = s (alpha_a,2 + alpha_b,2 + alpha_c,2 - pi) as for a triangle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoupledLinkage {
    /// a_2: joint 1 to the cylinder-2 mount on the base \[m\], > 0.
    pub a: f64,
    /// Direction of side a_2 in the base frame, from the forward horizontal in the joint-angle sense
    /// (positive: below the horizontal) \[rad\]. Default 0, the thesis's case (eq 3.38).
    #[serde(default)]
    pub a_angle: f64,
    /// c_2: joint 2 to the cylinder mount on link 2 \[m\], > 0.
    pub c: f64,
    /// alpha_c,2: fixed angle from side c_2 to the forward direction of link 2 \[rad\].
    pub alpha_c: f64,
    /// The sense in which alpha_a,2, alpha_b,2 and alpha_c,2 are measured.
    pub sense: RotationSense,
    /// Shortest cylinder length \[m\], > 0.
    pub length_min: f64,
    /// Longest cylinder length \[m\], > `length_min`.
    pub length_max: f64,
}

/// Cylinder 4 and the tool four-bar (Figure 3.3, eqs 3.42-3.47).
///
/// Points: J_4 the tool joint, P the rocker pivot on arm 3 (|J_4 P| = f), R the rocker tip
/// (|P R| = g), T the pin on the tool (|J_4 T| = j), and the connecting link |R T| = o. Cylinder 4
/// spans from its mount on arm 3 (|P B_4| = b) to its mount on the rocker (|P C_4| = c).
/// Going around P in `sense` from the extension of J_4 -> P beyond P: by alpha_a,4 to b, by
/// alpha_b,4 to c, by alpha_c,4 to the rocker, so the interior angle J_4-P-R is
/// theta_1 = pi - alpha_a - alpha_b - alpha_c (eq 3.42). Going around J_4 in `sense` from the backward
/// direction of arm 3: by alpha_f to side f, by beta_1 to the diagonal delta = |J_4 R|, by beta_2 to
/// side j, by alpha_j to the tool's forward direction: q_4 = s (alpha_f + beta_1 + beta_2 + alpha_j - pi)
/// (eq 3.46 is the case s = +1, alpha_f + alpha_j = pi / 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolLinkage {
    /// b_4: rocker pivot P to the cylinder mount on arm 3 \[m\], > 0.
    pub b: f64,
    /// c_4: rocker pivot P to the cylinder mount on the rocker \[m\], > 0.
    pub c: f64,
    /// alpha_a,4: fixed angle at P from the extension of J_4 -> P to side b \[rad\].
    pub alpha_a: f64,
    /// alpha_c,4: fixed angle at P from side c to the rocker P -> R \[rad\].
    pub alpha_c: f64,
    /// f: tool joint J_4 to the rocker pivot P, fixed on arm 3 \[m\], > 0.
    pub f: f64,
    /// g: rocker length P -> R \[m\], > 0.
    pub g: f64,
    /// j: tool joint J_4 to the tool pin T, fixed on the tool \[m\], > 0.
    pub j: f64,
    /// o: connecting link R -> T \[m\], > 0.
    pub o: f64,
    /// alpha_f: fixed angle at J_4 from the backward direction of arm 3 to side f \[rad\].
    pub alpha_f: f64,
    /// alpha_j: fixed angle at J_4 from side j to the tool's forward direction \[rad\].
    pub alpha_j: f64,
    /// The sense in which all the angles above are measured.
    pub sense: RotationSense,
    /// Shortest cylinder length \[m\], > 0.
    pub length_min: f64,
    /// Longest cylinder length \[m\], > `length_min`.
    pub length_max: f64,
}

fn finite(field: &str, value: f64) -> Result<(), Error> {
    config_io::field::finite(field, value)?;
    Ok(())
}

fn positive(field: &str, value: f64) -> Result<(), Error> {
    config_io::field::positive(field, value)?;
    Ok(())
}

fn non_negative(field: &str, value: f64) -> Result<(), Error> {
    config_io::field::non_negative(field, value)?;
    Ok(())
}

/// A magnitude beyond any machine of this kind (a plausibility bound, not a design limit):
/// refused so that a typing slip (`1e300` for `1.0`) does not run as a machine.
fn at_most(field: &str, value: f64, max: f64, unit: &str) -> Result<(), Error> {
    config_io::field::at_most(
        field,
        value,
        max,
        format!("must be within {max} {unit} in magnitude (a physical machine)"),
    )?;
    Ok(())
}

/// Longest base offset or link a robot may have \[m\].
const MAX_LENGTH_M: f64 = 100.0;
/// Heaviest link or tool a robot may have \[kg\].
const MAX_MASS_KG: f64 = 1.0e5;

fn angle(field: &str, value: f64) -> Result<(), Error> {
    finite(field, value)?;
    if value.abs() <= 2.0 * std::f64::consts::PI {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            value,
            "an angle in radians must lie within [-2 pi, 2 pi]",
        ))
    }
}

fn stroke(prefix: &str, length_min: f64, length_max: f64) -> Result<(), Error> {
    positive(&format!("{prefix}.length_min"), length_min)?;
    positive(&format!("{prefix}.length_max"), length_max)?;
    if length_max > length_min {
        Ok(())
    } else {
        Err(Error::invalid(
            format!("{prefix}.length_max"),
            length_max,
            format!("must exceed length_min = {length_min}"),
        ))
    }
}

fn center_of_mass(prefix: &str, com: &CenterOfMass) -> Result<(), Error> {
    finite(&format!("{prefix}.center_of_mass.along"), com.along)?;
    finite(&format!("{prefix}.center_of_mass.across"), com.across)
}

impl TriangleLinkage {
    fn validate(&self, prefix: &str) -> Result<(), Error> {
        positive(&format!("{prefix}.b"), self.b)?;
        positive(&format!("{prefix}.c"), self.c)?;
        angle(&format!("{prefix}.alpha_a"), self.alpha_a)?;
        angle(&format!("{prefix}.alpha_c"), self.alpha_c)?;
        stroke(prefix, self.length_min, self.length_max)?;
        let (low, high) = ((self.b - self.c).abs(), self.b + self.c);
        for (name, length) in [
            ("length_min", self.length_min),
            ("length_max", self.length_max),
        ] {
            if length <= low || length >= high {
                return Err(Error::invalid(
                    format!("{prefix}.{name}"),
                    length,
                    format!(
                        "the triangle with b = {} and c = {} closes only for |b - c| = {low} < L < b + c = {high} (eq 3.35's arccos domain)",
                        self.b, self.c
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl CoupledLinkage {
    fn validate(&self, prefix: &str) -> Result<(), Error> {
        positive(&format!("{prefix}.a"), self.a)?;
        angle(&format!("{prefix}.a_angle"), self.a_angle)?;
        positive(&format!("{prefix}.c"), self.c)?;
        angle(&format!("{prefix}.alpha_c"), self.alpha_c)?;
        stroke(prefix, self.length_min, self.length_max)
    }
}

impl ToolLinkage {
    fn validate(&self, prefix: &str) -> Result<(), Error> {
        for (name, value) in [
            ("b", self.b),
            ("c", self.c),
            ("f", self.f),
            ("g", self.g),
            ("j", self.j),
            ("o", self.o),
        ] {
            positive(&format!("{prefix}.{name}"), value)?;
        }
        for (name, value) in [
            ("alpha_a", self.alpha_a),
            ("alpha_c", self.alpha_c),
            ("alpha_f", self.alpha_f),
            ("alpha_j", self.alpha_j),
        ] {
            angle(&format!("{prefix}.{name}"), value)?;
        }
        stroke(prefix, self.length_min, self.length_max)?;
        let (low, high) = ((self.b - self.c).abs(), self.b + self.c);
        for (name, length) in [
            ("length_min", self.length_min),
            ("length_max", self.length_max),
        ] {
            if length <= low || length >= high {
                return Err(Error::invalid(
                    format!("{prefix}.{name}"),
                    length,
                    format!(
                        "the cylinder triangle with b = {} and c = {} closes only for {low} < L < {high} (eq 3.35's arccos domain)",
                        self.b, self.c
                    ),
                ));
            }
        }
        Ok(())
    }
}

impl RobotDescription {
    /// Field-level checks: finite numbers, positive lengths, non-negative masses and inertias,
    /// `length_min < length_max`, cylinder triangles that close at both stroke ends, four links,
    /// four home lengths inside the box. Errors name the field and the value.
    ///
    /// # Errors
    /// [`Error::Invalid`] for the first offending field.
    pub fn validate(&self) -> Result<(), Error> {
        positive("gravity", self.gravity)?;
        non_negative("base.height", self.base.height)?;
        non_negative("base.forward", self.base.forward)?;
        at_most("base.height", self.base.height, MAX_LENGTH_M, "m")?;
        at_most("base.forward", self.base.forward, MAX_LENGTH_M, "m")?;
        if self.links.len() != 4 {
            return Err(Error::invalid(
                "links",
                self.links.len(),
                "exactly 4 links are needed (boom, arm 2, arm 3, tool holder)",
            ));
        }
        for (i, link) in self.links.iter().enumerate() {
            let prefix = format!("links[{i}]");
            positive(&format!("{prefix}.length"), link.length)?;
            at_most(&format!("{prefix}.length"), link.length, MAX_LENGTH_M, "m")?;
            non_negative(&format!("{prefix}.mass"), link.mass)?;
            at_most(&format!("{prefix}.mass"), link.mass, MAX_MASS_KG, "kg")?;
            non_negative(&format!("{prefix}.inertia"), link.inertia)?;
            center_of_mass(&prefix, &link.center_of_mass)?;
        }
        non_negative("tool.mass", self.tool.mass)?;
        at_most("tool.mass", self.tool.mass, MAX_MASS_KG, "kg")?;
        non_negative("tool.inertia", self.tool.inertia)?;
        center_of_mass("tool", &self.tool.center_of_mass)?;
        self.chassis.validate()?;
        self.linkages.joint1.validate("linkages.joint1")?;
        match &self.linkages.joint2 {
            Joint2Linkage::OnBoom(linkage) => linkage.validate("linkages.joint2")?,
            Joint2Linkage::OnBase(linkage) => linkage.validate("linkages.joint2")?,
        }
        self.linkages.joint3.validate("linkages.joint3")?;
        self.linkages.joint4.validate("linkages.joint4")?;
        if self.home_lengths.len() != 4 {
            return Err(Error::invalid(
                "home_lengths",
                self.home_lengths.len(),
                "exactly 4 cylinder lengths are needed",
            ));
        }
        let strokes = self.strokes();
        for (i, (&length, (low, high))) in self.home_lengths.iter().zip(strokes).enumerate() {
            finite(&format!("home_lengths[{i}]"), length)?;
            if length < low || length > high {
                return Err(Error::invalid(
                    format!("home_lengths[{i}]"),
                    length,
                    format!(
                        "must lie within the stroke of cylinder {} [{low}, {high}] m",
                        i + 1
                    ),
                ));
            }
        }
        Ok(())
    }

    /// `(length_min, length_max)` of cylinders 1 to 4 \[m\].
    #[must_use]
    pub fn strokes(&self) -> [(f64, f64); 4] {
        let l = &self.linkages;
        let joint2 = match &l.joint2 {
            Joint2Linkage::OnBoom(t) => (t.length_min, t.length_max),
            Joint2Linkage::OnBase(c) => (c.length_min, c.length_max),
        };
        [
            (l.joint1.length_min, l.joint1.length_max),
            joint2,
            (l.joint3.length_min, l.joint3.length_max),
            (l.joint4.length_min, l.joint4.length_max),
        ]
    }
}
