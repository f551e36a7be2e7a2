//! The cylinder <-> joint maps of section 3.3.2: triangle linkages (eqs 3.33-3.37), the coupled
//! joint 2 with cylinder 2 on the base (eqs 3.38-3.41) and the tool four-bar of joint 4
//! (eqs 3.42-3.47), with the corrections listed in `docs/robot.md`.
//!
//! The forward map and its Jacobian xi are written once, generically over [`Real`], so that the same
//! analytic expressions evaluated on dual numbers give d(xi)/dt exactly.

use std::f64::consts::PI;

use crate::Error;
use crate::description::{CoupledLinkage, Joint2Linkage, Linkages, ToolLinkage, TriangleLinkage};
use crate::real::Real;

/// `low < value < high`; false for NaN.
#[inline]
pub(crate) fn inside(value: f64, low: f64, high: f64) -> bool {
    value > low && value < high
}

/// `value > 0`; false for NaN.
#[inline]
pub(crate) fn positive(value: f64) -> bool {
    value > 0.0
}

/// `value >= minimum`; false for NaN.
#[inline]
pub(crate) fn at_least(value: f64, minimum: f64) -> bool {
    value >= minimum
}

/// One closed triangle with the variable side `length` opposite the angle.
struct Triangle<T> {
    /// The angle opposite `length` (alpha_b, eq 3.35) [rad].
    angle: T,
    /// d angle / d length (eq 3.37 without the sense sign) [rad/m].
    d_length: T,
    /// d angle / d b, the adjacent side `b` held variable (needed for the coupled joint) [rad/m].
    d_side_b: T,
}

/// The angle opposite `length` in the triangle with adjacent sides `b`, `c` (law of cosines,
/// eq 3.33 corrected to `L^2 = b^2 + c^2 - 2 b c cos(alpha_b)`, solved as eq 3.35), with its partial
/// derivatives. `None` when the triangle does not close (`|b - c| < L < b + c` violated).
#[inline]
fn triangle<T: Real>(b: T, c: f64, length: T) -> Option<Triangle<T>> {
    let cosine = (b * b + c * c - length * length) / (b * (2.0 * c));
    let cos_re = cosine.re();
    if !inside(cos_re, -1.0, 1.0) {
        return None;
    }
    // sin(alpha_b) = sqrt(4 b^2 c^2 - (b^2 + c^2 - L^2)^2) / (2 b c), written to keep precision.
    let sine = ((-cosine + 1.0) * (cosine + 1.0)).sqrt();
    let angle = cosine.acos();
    let d_length = length / (b * sine * c);
    let d_side_b = -(b * b - c * c + length * length) / (b * b * sine * (2.0 * c));
    Some(Triangle {
        angle,
        d_length,
        d_side_b,
    })
}

/// The law of cosines: the side opposite `angle` between sides `b` and `c`.
#[inline]
fn opposite_side(b: f64, c: f64, angle: f64) -> f64 {
    (b * b + c * c - 2.0 * b * c * angle.cos()).sqrt()
}

/// q = f(L) and the non-zero entries of xi = dq/dL.
pub(crate) struct JointMap<T> {
    /// Joint angles q_1..q_4 [rad].
    pub joints: [T; 4],
    /// dq1/dL1 [rad/m].
    pub xi11: T,
    /// dq2/dL1, the coupling entry (zero when cylinder 2 sits on the boom) [rad/m].
    pub xi21: T,
    /// dq2/dL2 [rad/m].
    pub xi22: T,
    /// dq3/dL3 [rad/m].
    pub xi33: T,
    /// dq4/dL4 [rad/m].
    pub xi44: T,
}

/// The interior angles of the tool four-bar at one cylinder-4 length (diagnostics and validation).
#[derive(Debug, Clone, Copy)]
pub(crate) struct FourBarAngles {
    /// Interior angle J_4-P-R [rad].
    pub theta1: f64,
    /// Angle at J_4 from side f to the diagonal [rad].
    pub beta1: f64,
    /// Angle at J_4 from the diagonal to side j [rad].
    pub beta2: f64,
    /// Signed transmission angle at R between R->P and R->T, measured in the linkage's sense [rad].
    pub transmission: f64,
    /// The diagonal delta = |J_4 R| [m].
    pub delta: f64,
}

/// The linkage geometry of the robot with everything the maps need.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinkageSet {
    /// The description's linkages.
    pub linkages: Linkages,
    /// Boom length r_1 (joint 1 to joint 2) [m], the side of the coupling triangle.
    pub boom_length: f64,
    /// Orientation (+1 or -1) of the triangle (P, R, T) in the tool linkage's sense over the stroke:
    /// selects the branch of the four-bar in the inverse map.
    pub four_bar_orientation: f64,
}

/// q_i and dq_i/dL_i of a triangle linkage (eqs 3.34-3.37 with the sense sign).
#[inline]
fn triangle_joint<T: Real>(
    linkage: &TriangleLinkage,
    length: T,
    cylinder: usize,
) -> Result<(T, T), Error> {
    let s = linkage.sense.sign();
    let t = triangle(T::constant(linkage.b), linkage.c, length).ok_or(Error::OutsideLinkage {
        cylinder,
        length: length.re(),
        reason: "the cylinder triangle (b, c, L) does not close",
    })?;
    let q = (t.angle + (linkage.alpha_a + linkage.alpha_c - PI)) * s;
    Ok((q, t.d_length * s))
}

/// b_2 and alpha_a,2 of the coupled joint as functions of q_1 (eqs 3.38-3.39, written with atan2 so
/// that alpha_a,2 is unambiguous beyond 90 degrees), with their derivatives by q_1.
struct Coupling<T> {
    b: T,
    alpha_a: T,
    d_b: T,
    d_alpha_a: T,
}

#[inline]
fn coupling<T: Real>(linkage: &CoupledLinkage, boom_length: f64, q1: T) -> Coupling<T> {
    let s = linkage.sense.sign();
    let (a, r) = (linkage.a, boom_length);
    // gamma: angle at joint 1 from the boom to side a_2 (the thesis's -q_1 when a_angle = 0).
    let gamma = -q1 + linkage.a_angle;
    let (sin_g, cos_g) = (gamma.sin(), gamma.cos());
    let b_squared = -cos_g * (2.0 * a * r) + (a * a + r * r);
    let b = b_squared.sqrt();
    let alpha_a = (sin_g * (-s * a)).atan2(-cos_g * a + r);
    let d_b = -sin_g * (a * r) / b;
    let d_alpha_a = (cos_g * r - a) * (s * a) / b_squared;
    Coupling {
        b,
        alpha_a,
        d_b,
        d_alpha_a,
    }
}

/// q_4 and dq_4/dL_4 through the tool four-bar (eqs 3.42-3.47, corrected: the sides of eqs 3.44-3.45
/// are `2 delta f` and `2 delta j`).
#[inline]
fn tool_joint<T: Real>(linkage: &ToolLinkage, length: T) -> Result<(T, T), Error> {
    let outside = |reason| Error::OutsideLinkage {
        cylinder: 4,
        length: length.re(),
        reason,
    };
    let s = linkage.sense.sign();
    let cylinder = triangle(T::constant(linkage.b), linkage.c, length)
        .ok_or_else(|| outside("the cylinder triangle (b, c, L) does not close"))?;
    // Eq 3.42: interior angle J4-P-R.
    let theta1 = -cylinder.angle + (PI - linkage.alpha_a - linkage.alpha_c);
    if !inside(theta1.re(), 0.0, PI) {
        return Err(outside(
            "the rocker passes the line through the tool joint and its pivot (theta_1 outside (0, pi))",
        ));
    }
    let (f, g, j, o) = (linkage.f, linkage.g, linkage.j, linkage.o);
    // Eq 3.43.
    let delta_squared = -theta1.cos() * (2.0 * f * g) + (f * f + g * g);
    let delta = delta_squared.sqrt();
    // Eqs 3.44-3.45, corrected.
    let cos_beta1 = (delta_squared + (f * f - g * g)) / (delta * (2.0 * f));
    let cos_beta2 = (delta_squared + (j * j - o * o)) / (delta * (2.0 * j));
    if !inside(cos_beta2.re(), -1.0, 1.0) {
        return Err(outside(
            "the tool-side triangle (j, o, delta) does not close",
        ));
    }
    if !inside(cos_beta1.re(), -1.0, 1.0) {
        return Err(outside(
            "the pivot-side triangle (f, g, delta) is degenerate",
        ));
    }
    let beta1 = cos_beta1.acos();
    let beta2 = cos_beta2.acos();
    let sin_beta1 = ((-cos_beta1 + 1.0) * (cos_beta1 + 1.0)).sqrt();
    let sin_beta2 = ((-cos_beta2 + 1.0) * (cos_beta2 + 1.0)).sqrt();
    // Eq 3.46 generalised: q4 = s (alpha_f + beta1 + beta2 + alpha_j - pi).
    let q4 = (beta1 + beta2 + (linkage.alpha_f + linkage.alpha_j - PI)) * s;
    // Eq 3.47 by the chain rule: dq4/dL4 = s (dbeta1/ddelta + dbeta2/ddelta) ddelta/dtheta1 dtheta1/dL4.
    let d_beta1 = -(delta_squared + (g * g - f * f)) / (delta_squared * sin_beta1 * (2.0 * f));
    let d_beta2 = -(delta_squared + (o * o - j * j)) / (delta_squared * sin_beta2 * (2.0 * j));
    let d_delta = theta1.sin() * (f * g) / delta;
    let d_theta1 = -cylinder.d_length;
    Ok((q4, (d_beta1 + d_beta2) * d_delta * d_theta1 * s))
}

impl LinkageSet {
    /// q = f(L) and xi = dq/dL (eqs 3.34-3.47, 3.52), on any scalar type.
    #[inline]
    pub(crate) fn forward<T: Real>(&self, lengths: [T; 4]) -> Result<JointMap<T>, Error> {
        let l = &self.linkages;
        let (q1, xi11) = triangle_joint(&l.joint1, lengths[0], 1)?;
        let (q2, xi21, xi22) = match &l.joint2 {
            Joint2Linkage::OnBoom(linkage) => {
                let (q2, xi22) = triangle_joint(linkage, lengths[1], 2)?;
                (q2, T::constant(0.0), xi22)
            }
            Joint2Linkage::OnBase(linkage) => {
                let s = linkage.sense.sign();
                let k = coupling(linkage, self.boom_length, q1);
                if !positive(k.b.re()) {
                    return Err(Error::OutsideLinkage {
                        cylinder: 1,
                        length: lengths[0].re(),
                        reason: "joint 2 coincides with the base mount of cylinder 2 (b_2 = 0)",
                    });
                }
                let t = triangle(k.b, linkage.c, lengths[1]).ok_or(Error::OutsideLinkage {
                    cylinder: 2,
                    length: lengths[1].re(),
                    reason: "the coupled cylinder triangle (b_2(q_1), c_2, L_2) does not close",
                })?;
                let q2 = (k.alpha_a + t.angle + (linkage.alpha_c - PI)) * s;
                // Eq 3.40: both alpha_a,2 and alpha_b,2 (through b_2) depend on q_1(L_1).
                let xi21 = (k.d_alpha_a + t.d_side_b * k.d_b) * xi11 * s;
                (q2, xi21, t.d_length * s)
            }
        };
        let (q3, xi33) = triangle_joint(&l.joint3, lengths[2], 3)?;
        let (q4, xi44) = tool_joint(&l.joint4, lengths[3])?;
        Ok(JointMap {
            joints: [q1, q2, q3, q4],
            xi11,
            xi21,
            xi22,
            xi33,
            xi44,
        })
    }

    /// L = f^-1(q): the inverse of [`LinkageSet::forward`], in closed form.
    pub(crate) fn inverse(&self, joints: [f64; 4]) -> Result<[f64; 4], Error> {
        let l = &self.linkages;
        let l1 = triangle_inverse(&l.joint1, joints[0], 1)?;
        let l2 = match &l.joint2 {
            Joint2Linkage::OnBoom(linkage) => triangle_inverse(linkage, joints[1], 2)?,
            Joint2Linkage::OnBase(linkage) => {
                let k = coupling(linkage, self.boom_length, joints[0]);
                if !positive(k.b) {
                    return Err(Error::OutsideJointRange {
                        joint: 1,
                        angle: joints[0],
                        reason: "joint 2 coincides with the base mount of cylinder 2 (b_2 = 0)",
                    });
                }
                let alpha_b = linkage.sense.sign() * joints[1] + PI - k.alpha_a - linkage.alpha_c;
                if !inside(alpha_b, 0.0, PI) {
                    return Err(Error::OutsideJointRange {
                        joint: 2,
                        angle: joints[1],
                        reason: "the coupled cylinder triangle would need alpha_b,2 outside (0, pi)",
                    });
                }
                opposite_side(k.b, linkage.c, alpha_b)
            }
        };
        let l3 = triangle_inverse(&l.joint3, joints[2], 3)?;
        let l4 = self.tool_inverse(joints[3])?;
        Ok([l1, l2, l3, l4])
    }

    /// Cylinder-4 length for a tool angle: the four-bar closed by intersecting the circles about P
    /// (radius g) and T (radius o), on the branch of the validated stroke.
    fn tool_inverse(&self, q4: f64) -> Result<f64, Error> {
        let t = &self.linkages.joint4;
        let outside = |reason| Error::OutsideJointRange {
            joint: 4,
            angle: q4,
            reason,
        };
        let phi = t.sense.sign() * q4 + PI - t.alpha_f - t.alpha_j;
        if !inside(phi, 0.0, 2.0 * PI) {
            return Err(outside("beta_1 + beta_2 would leave (0, 2 pi)"));
        }
        // Local coordinates: J4 at the origin, P on the first axis, angles positive in the sense.
        let (tool_u, tool_v) = (t.j * phi.cos(), t.j * phi.sin());
        let rocker = circle_intersection(
            (t.f, 0.0),
            t.g,
            (tool_u, tool_v),
            t.o,
            self.four_bar_orientation,
        )
        .ok_or_else(|| outside("the four-bar cannot be closed (|P T| outside [|g - o|, g + o])"))?;
        let (r_u, r_v) = rocker;
        if !positive(r_v) {
            return Err(outside(
                "the rocker would pass the line through the tool joint and its pivot",
            ));
        }
        if !positive(r_u * tool_v - r_v * tool_u) {
            return Err(outside(
                "the connecting link would pass the tool joint (beta_2 outside (0, pi))",
            ));
        }
        let theta1 = (-(r_u - t.f) / t.g).clamp(-1.0, 1.0).acos();
        let alpha_b = PI - theta1 - t.alpha_a - t.alpha_c;
        if !inside(alpha_b, 0.0, PI) {
            return Err(outside(
                "the cylinder triangle would need alpha_b,4 outside (0, pi)",
            ));
        }
        Ok(opposite_side(t.b, t.c, alpha_b))
    }

    /// The four-bar's interior angles at a cylinder-4 length (for validation and reports).
    pub(crate) fn four_bar_angles(&self, length: f64) -> Result<FourBarAngles, Error> {
        let t = &self.linkages.joint4;
        let (q4, _) = tool_joint(t, length)?;
        let cylinder = triangle(t.b, t.c, length).ok_or(Error::OutsideLinkage {
            cylinder: 4,
            length,
            reason: "the cylinder triangle (b, c, L) does not close",
        })?;
        let theta1 = PI - cylinder.angle - t.alpha_a - t.alpha_c;
        let delta = (t.f * t.f + t.g * t.g - 2.0 * t.f * t.g * theta1.cos()).sqrt();
        let beta1 = ((t.f * t.f + delta * delta - t.g * t.g) / (2.0 * t.f * delta))
            .clamp(-1.0, 1.0)
            .acos();
        let phi = t.sense.sign() * q4 + PI - t.alpha_f - t.alpha_j;
        let beta2 = phi - beta1;
        // Local coordinates as in the inverse map.
        let (p_u, p_v) = (t.f, 0.0);
        let (r_u, r_v) = (t.f - t.g * theta1.cos(), t.g * theta1.sin());
        let (tool_u, tool_v) = (t.j * phi.cos(), t.j * phi.sin());
        let (to_p, to_t) = ((p_u - r_u, p_v - r_v), (tool_u - r_u, tool_v - r_v));
        let transmission =
            (to_p.0 * to_t.1 - to_p.1 * to_t.0).atan2(to_p.0 * to_t.0 + to_p.1 * to_t.1);
        Ok(FourBarAngles {
            theta1,
            beta1,
            beta2,
            transmission,
            delta,
        })
    }
}

/// The intersection of the circle about `p` with radius `rp` and the circle about `t` with radius
/// `rt` for which the triangle (p, point, t) has the orientation `orientation` (the sign of the
/// cross product (point - p) x (t - p)).
fn circle_intersection(
    p: (f64, f64),
    rp: f64,
    t: (f64, f64),
    rt: f64,
    orientation: f64,
) -> Option<(f64, f64)> {
    let (du, dv) = (t.0 - p.0, t.1 - p.1);
    let distance = du.hypot(dv);
    if !inside(distance, (rp - rt).abs(), rp + rt) {
        return None;
    }
    let along = (rp * rp - rt * rt + distance * distance) / (2.0 * distance);
    let across = (rp * rp - along * along).max(0.0).sqrt();
    let (eu, ev) = (du / distance, dv / distance);
    let (mu, mv) = (p.0 + along * eu, p.1 + along * ev);
    // (point - p) x (t - p) = -across * distance * side for point = m + side * across * (-ev, eu).
    let side = -orientation.signum();
    Some((mu - side * across * ev, mv + side * across * eu))
}

/// L_i of a triangle linkage for the joint angle q_i (eqs 3.34/3.36 solved for alpha_b, then 3.33).
fn triangle_inverse(linkage: &TriangleLinkage, q: f64, joint: usize) -> Result<f64, Error> {
    let alpha_b = linkage.sense.sign() * q + PI - linkage.alpha_a - linkage.alpha_c;
    if !inside(alpha_b, 0.0, PI) {
        return Err(Error::OutsideJointRange {
            joint,
            angle: q,
            reason: "the cylinder triangle would need alpha_b outside (0, pi)",
        });
    }
    Ok(opposite_side(linkage.b, linkage.c, alpha_b))
}
