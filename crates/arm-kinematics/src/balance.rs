//! The machine's balance (thesis 6.2: the centre of mass as a null-space objective; not in the
//! thesis's model): the centre of mass of arm, tool, payload and chassis
//! ([`crate::Chassis`]), its derivative in the cylinder lengths, and the tipping margin, the
//! distance of its ground projection from the nearest edge of the support polygon (static: at
//! the thesis's 0.1 m/s the arm's accelerations move the zero-moment point by
//! `z_com a / g`, under a millimetre for the 0.5 m/s^2 of a corner with the centre of mass
//! 0.7 m up).
//!
//! ```text
//! x_com = (m_c x_c + sum_b m_b x_b(q(L))) / M          b: links 1-4, tool, payload
//! d x_com / dL = (1/M) sum_b m_b J_b,x(q) xi(L)         J_b,x: x row of eq 2.26 at the body's point
//! margin = min over edges e of n_e . (p - a_e)          n_e inward unit normal, p = (x_com, y_com)
//! ```

use nalgebra::{Vector3, Vector4};

use crate::Error;
use crate::description::CenterOfMass;
use crate::robot::Robot;

/// The cylinder forces per kilogram of a point mass carried by link 4 (the tool), at a distance
/// `s` along the tool from joint 4 \[N/kg\]: F = m (at_joint + s per_metre), the gradient of
/// m g z(L) (eq 3.51 with F_ext = xi^T g(q); positive resists extension). A payload at the tool
/// point has s = r_4; `tool_length` is r_4 \[m\]. What the tool-mass estimator regresses the
/// measured cylinder forces on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadRegressors {
    /// g dz/dL of joint 4's axis \[N/kg\].
    pub at_joint: Vector4<f64>,
    /// g d(x_4,z)/dL, the change per metre along the tool \[N/(kg m)\].
    pub per_metre: Vector4<f64>,
    /// The tool's length r_4 from joint 4 to the tool point \[m\].
    pub tool_length: f64,
}

impl PayloadRegressors {
    /// The cylinder forces per kilogram of a point mass at the tool point \[N/kg\].
    #[must_use]
    pub fn at_tool_point(&self) -> Vector4<f64> {
        self.at_joint + self.per_metre * self.tool_length
    }
}

/// The balance of the machine at one configuration (see the module docs). SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Balance {
    /// Centre of mass of the whole machine (x, y, z) \[m\].
    pub centre_of_mass: Vector3<f64>,
    /// Total mass: chassis, arm, tool and payload \[kg\].
    pub total_mass: f64,
    /// d x_com / dL per cylinder \[m/m\].
    pub gradient: Vector4<f64>,
    /// Signed distance of the ground projection (x_com, y_com) from the nearest edge of the
    /// support polygon \[m\]: positive inside, negative when the machine would tip.
    pub margin: f64,
    /// The x of the most central ground point along the line y = y_com: the middle of the
    /// polygon's chord there \[m\] (the point farthest from the front and rear edges).
    pub central_x: f64,
}

/// Signed distance of `point` (x, y) from the nearest edge of the convex `polygon` \[m\]:
/// positive inside. The polygon's corners are in order, either sense (as
/// [`crate::Chassis::support_polygon`] is validated).
#[must_use]
pub fn polygon_margin(polygon: &[[f64; 2]], point: [f64; 2]) -> f64 {
    let n = polygon.len();
    let area2: f64 = (0..n)
        .map(|i| {
            let (a, b) = (polygon[i], polygon[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    let sense = area2.signum();
    let mut margin = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let length = ex.hypot(ey);
        // Inward normal: the edge turned towards the interior (left for counter-clockwise).
        let (nx, ny) = (-ey * sense / length, ex * sense / length);
        margin = margin.min(nx * (point[0] - a[0]) + ny * (point[1] - a[1]));
    }
    margin
}

/// The middle of the chord of `polygon` along the line y = `y` \[m\]; the mean of the corners'
/// x when the line misses the polygon.
#[must_use]
pub fn chord_middle(polygon: &[[f64; 2]], y: f64) -> f64 {
    let n = polygon.len();
    let (mut low, mut high) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        let (y0, y1) = (a[1].min(b[1]), a[1].max(b[1]));
        if y < y0 || y > y1 {
            continue;
        }
        let xs = if (b[1] - a[1]).abs() < 1e-15 {
            [a[0], b[0]]
        } else {
            let x = a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            [x, x]
        };
        for x in xs {
            low = low.min(x);
            high = high.max(x);
        }
    }
    if low <= high {
        0.5 * (low + high)
    } else {
        polygon.iter().map(|p| p[0]).sum::<f64>() / n as f64
    }
}

impl Robot {
    /// The cylinder forces \[N\] that gravity on the arm's own bodies (links 1-4 and the tool of
    /// the description, no payload) puts on the cylinders at `lengths` \[m\]: the gradient of the
    /// potential energy, F = d/dL sum_b m_b g z_b(L) = sum_b m_b g (J_b,z(q) xi(L))^T (eq 3.51
    /// with g(q) the gravity torques; positive resists extension). Kinematics and masses only:
    /// what a controller that does not know the dynamics needs to read a payload off its
    /// cylinder forces.
    ///
    /// # Errors
    /// As [`Robot::joint_angles`].
    pub fn gravity_cylinder_forces(&self, lengths: &Vector4<f64>) -> Result<Vector4<f64>, Error> {
        let (joints, xi) = self.joints_and_xi(lengths)?;
        let frames = self.frames(&joints);
        let mut d_potential_dq = nalgebra::RowVector4::<f64>::zeros();
        for body in self.rigid_bodies() {
            if body.mass == 0.0 {
                continue;
            }
            let point = Robot::body_point(&frames, body.link, &body.center_of_mass);
            let jacobian = Robot::point_jacobian(&frames, &point, body.link);
            d_potential_dq += jacobian.row(2) * body.mass;
        }
        Ok((d_potential_dq * xi).transpose() * self.gravity())
    }

    /// The cylinder forces per kilogram of a point mass on the tool at `lengths` \[m\]
    /// ([`PayloadRegressors`]).
    ///
    /// # Errors
    /// As [`Robot::joint_angles`].
    pub fn payload_regressors(&self, lengths: &Vector4<f64>) -> Result<PayloadRegressors, Error> {
        let (joints, xi) = self.joints_and_xi(lengths)?;
        let frames = self.frames(&joints);
        let joint4 = frames[3].fixed_view::<3, 1>(0, 3).into_owned();
        let tip = frames[4].fixed_view::<3, 1>(0, 3).into_owned();
        let tool_length = self.link_lengths()[3];
        let g = self.gravity();
        let at_joint: Vector4<f64> =
            (Robot::point_jacobian(&frames, &joint4, 4).row(2) * xi).transpose() * g;
        let at_tip: Vector4<f64> =
            (Robot::point_jacobian(&frames, &tip, 4).row(2) * xi).transpose() * g;
        let per_metre = if tool_length > 0.0 {
            (at_tip - at_joint) / tool_length
        } else {
            Vector4::zeros()
        };
        Ok(PayloadRegressors {
            at_joint,
            per_metre,
            tool_length,
        })
    }

    /// The machine's balance at `lengths` \[m\] with `payload` \[kg\] at the tool point (where
    /// a payload estimated from the cylinder forces sits; [`Robot::balance`] puts it at the
    /// tool's centre of mass).
    ///
    /// # Errors
    /// As [`Robot::balance`].
    pub fn balance_at_tool_point(
        &self,
        lengths: &Vector4<f64>,
        payload: f64,
    ) -> Result<Balance, Error> {
        let offset = CenterOfMass {
            along: self.link_lengths()[3],
            across: 0.0,
        };
        self.balance_with_payload_at(lengths, payload, offset)
    }

    /// The machine's balance at cylinder lengths `lengths` \[m\] with `payload` \[kg\] at the
    /// tool's centre of mass (see the module docs).
    ///
    /// # Errors
    /// As [`Robot::joint_angles`]; [`Error::NonFinite`] for a non-finite payload;
    /// [`Error::Invalid`] for a negative one, or a machine without mass.
    pub fn balance(&self, lengths: &Vector4<f64>, payload: f64) -> Result<Balance, Error> {
        let offset = self.rigid_bodies()[4].center_of_mass;
        self.balance_with_payload_at(lengths, payload, offset)
    }

    fn balance_with_payload_at(
        &self,
        lengths: &Vector4<f64>,
        payload: f64,
        offset: CenterOfMass,
    ) -> Result<Balance, Error> {
        if !payload.is_finite() {
            return Err(Error::NonFinite {
                name: "payload".to_owned(),
                value: payload,
            });
        }
        if payload < 0.0 {
            return Err(Error::invalid("payload", payload, "must be >= 0 kg"));
        }
        let (joints, xi) = self.joints_and_xi(lengths)?;
        let frames = self.frames(&joints);
        let chassis = &self.description().chassis;
        let mut moment = Vector3::from(chassis.center_of_mass) * chassis.mass;
        let mut total = chassis.mass;
        let mut d_moment_dq = nalgebra::RowVector4::<f64>::zeros();
        let bodies = self.rigid_bodies();
        let tool = bodies[4];
        let payload_body = (tool.link, payload, offset);
        for (link, mass, offset) in bodies
            .iter()
            .map(|b| (b.link, b.mass, b.center_of_mass))
            .chain(std::iter::once(payload_body))
        {
            if mass == 0.0 {
                continue;
            }
            let point = Robot::body_point(&frames, link, &offset);
            moment += point * mass;
            total += mass;
            let jacobian = Robot::point_jacobian(&frames, &point, link);
            d_moment_dq += jacobian.row(0) * mass;
        }
        if total <= 0.0 {
            return Err(Error::invalid(
                "chassis.mass",
                chassis.mass,
                "the machine has no mass: its centre of mass is undefined",
            ));
        }
        let centre = moment / total;
        let gradient: Vector4<f64> = (d_moment_dq * xi / total).transpose();
        let polygon = &chassis.support_polygon;
        Ok(Balance {
            centre_of_mass: centre,
            total_mass: total,
            gradient,
            margin: polygon_margin(polygon, [centre[0], centre[1]]),
            central_x: chord_middle(polygon, centre[1]),
        })
    }
}
