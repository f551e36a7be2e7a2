//! Euler-Lagrange rigid-body dynamics of the four-link manipulator and the equivalent cylinder forces.
//!
//! What it does: for joint angles q and rates qdot of an [`arm_kinematics::Robot`] it computes the
//! inertia matrix D(q) (eqs 2.42-2.44), its partial derivatives, the Christoffel matrix C(q, qdot)
//! (eqs 2.51-2.53, 2.55), the gravity vector g(q) = dP/dq (eqs 2.45-2.46, 2.56-2.57), the joint torques
//! of eq 2.54 and the forward dynamics (its inverse). Through the cylinder-joint Jacobian xi it maps
//! torques to cylinder forces F_ext = xi^T tau (eq 3.51) and forms the cylinder-space dynamics
//! D_tilde L'' + C_tilde L' + g_tilde = F_ext (eqs 3.52-3.55), with d(xi)/dt from the kinematics crate
//! (exact, by dual numbers). The thesis's plant uses gravity only (`g_tilde`); the full form is here
//! for the harness to choose.
//!
//! Main types: [`Dynamics`] (all maps, built from a robot), [`CylinderDynamics`] (D_tilde, C_tilde,
//! g_tilde at one state), [`GravityEnvelope`] (the largest gravity forces over the cylinder box),
//! [`Error`].
//!
//! Conventions: SI units. Gravity acts along -z; the potential energy is P = sum m g z_cm. A positive
//! torque tau_i turns joint i in its positive sense (clockwise in the XZ picture, downward); a positive
//! cylinder force F_i is the force the cylinder must exert along its extension to produce the torques
//! (it pushes: compression), equal to the external load F_ext of eq 3.51 that the cylinder holds.
//! The arm is planar with parallel joint axes (the world y axis), so each body's angular velocity is
//! along y and only its moment of inertia about that axis enters (the I_zz of its link frame).
//!
//! ```
//! use arm_dynamics::Dynamics;
//! use arm_kinematics::Robot;
//! let dynamics = Dynamics::new(&Robot::default_machine());
//! let forces = dynamics.gravity_cylinder_forces(&dynamics.robot().home_lengths()).expect("home is valid");
//! assert!(forces.iter().all(|f| f.abs() < 4.0e4));
//! ```

use arm_kinematics::{ArmState, RigidBody, Robot};
use nalgebra::{Matrix3x4, Matrix4, Vector3, Vector4};

/// Everything that can go wrong in this crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The kinematics failed (non-finite input, outside the linkage domain).
    #[error(transparent)]
    Kinematics(#[from] arm_kinematics::Error),
    /// An input that is NaN or infinite.
    #[error("input `{name}` is not finite: {value}")]
    NonFinite {
        /// The argument, with the component index.
        name: String,
        /// The value.
        value: f64,
    },
    /// The inertia matrix is not positive definite (only for degenerate, massless arms).
    #[error("the inertia matrix D(q) is singular at q = {joints:?} rad")]
    SingularInertia {
        /// The joint angles \[rad\].
        joints: [f64; 4],
    },
    /// A parameter outside its range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    Invalid {
        /// The parameter.
        name: &'static str,
        /// The value, formatted.
        value: String,
        /// Why it is rejected.
        reason: &'static str,
    },
}

/// The cylinder-space dynamics at one state (eq 3.55):
/// `mass * L'' + coriolis * L' + gravity = F_ext`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderDynamics {
    /// The kinematic state at the cylinder lengths (q, pose, xi, J, J_bar).
    pub state: ArmState,
    /// d(xi)/dt along the cylinder velocity [rad/(m s)].
    pub xi_rate: Matrix4<f64>,
    /// D_tilde = xi^T D xi \[kg\].
    pub mass: Matrix4<f64>,
    /// C_tilde = xi^T (D d(xi)/dt + C(q, xi L') xi) [kg/s].
    pub coriolis: Matrix4<f64>,
    /// g_tilde = xi^T g(q) \[N\].
    pub gravity: Vector4<f64>,
}

/// Extremes of the gravity-holding cylinder forces g_tilde = xi^T g(q) over the cylinder box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GravityEnvelope {
    /// Largest pushing force per cylinder \[N\] (0 if the cylinder never pushes), and where.
    pub max_compression: [(f64, Vector4<f64>); 4],
    /// Largest pulling force per cylinder \[N\] (as a positive number; 0 if it never pulls), and where.
    pub max_tension: [(f64, Vector4<f64>); 4],
    /// Number of configurations evaluated.
    pub samples: usize,
}

/// The rigid-body dynamics of a robot.
#[derive(Debug, Clone)]
pub struct Dynamics {
    robot: Robot,
    bodies: [RigidBody; 5],
    gravity: f64,
}

/// World positions of the joint axes (origins of frames 0..4) and of the body centres of mass.
struct Points {
    origins: [Vector3<f64>; 5],
    centers: [Vector3<f64>; 5],
}

fn check_finite(name: &str, values: &Vector4<f64>) -> Result<(), Error> {
    match values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((i, &value)) => Err(Error::NonFinite {
            name: format!("{name}[{i}]"),
            value,
        }),
        None => Ok(()),
    }
}

/// The linear velocity Jacobian (rows x, y, z) of a point on link `link` (eq 2.26, upper half):
/// column j is z_{j-1} x (p - t_{j-1}) = y x (p - o_j) for j < link.
#[inline]
fn linear_jacobian(
    origins: &[Vector3<f64>; 5],
    point: &Vector3<f64>,
    link: usize,
) -> Matrix3x4<f64> {
    let axis = Vector3::new(0.0, 1.0, 0.0);
    let mut jacobian = Matrix3x4::zeros();
    for (j, origin) in origins.iter().enumerate().take(link) {
        jacobian.set_column(j, &axis.cross(&(point - origin)));
    }
    jacobian
}

/// The angular velocity Jacobian's y row of a body on link `link`: ones for the joints before it.
#[inline]
fn angular_row(link: usize) -> Vector4<f64> {
    Vector4::from_fn(|j, _| if j < link { 1.0 } else { 0.0 })
}

impl Dynamics {
    /// The dynamics of `robot` with its gravitational acceleration.
    #[must_use]
    pub fn new(robot: &Robot) -> Self {
        Self {
            robot: robot.clone(),
            bodies: robot.rigid_bodies(),
            gravity: robot.gravity(),
        }
    }

    /// The same dynamics with another gravitational acceleration [m/s^2] (0 for a free-floating check).
    ///
    /// # Errors
    /// [`Error::Invalid`] for a negative or non-finite value.
    pub fn with_gravity(mut self, gravity: f64) -> Result<Self, Error> {
        if !(gravity.is_finite() && gravity >= 0.0) {
            return Err(Error::Invalid {
                name: "gravity",
                value: gravity.to_string(),
                reason: "must be finite and >= 0 [m/s^2]",
            });
        }
        self.gravity = gravity;
        Ok(self)
    }

    /// The robot.
    #[must_use]
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Gravitational acceleration [m/s^2].
    #[must_use]
    pub fn gravity(&self) -> f64 {
        self.gravity
    }

    #[inline]
    fn points(&self, joints: &Vector4<f64>) -> Points {
        let frames = self.robot.frames(joints);
        let origins = frames.map(|f| f.fixed_view::<3, 1>(0, 3).into_owned());
        let centers = self
            .bodies
            .map(|b| Robot::body_point(&frames, b.link, &b.center_of_mass));
        Points { origins, centers }
    }

    /// World positions of the five bodies' centres of mass (links 1..4, tool) \[m\].
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn centers_of_mass(&self, joints: &Vector4<f64>) -> Result<[Vector3<f64>; 5], Error> {
        check_finite("joints", joints)?;
        Ok(self.points(joints).centers)
    }

    /// Potential energy P = sum m_i g z_i (eqs 2.45-2.46) \[J\], zero at ground height.
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn potential_energy(&self, joints: &Vector4<f64>) -> Result<f64, Error> {
        check_finite("joints", joints)?;
        let points = self.points(joints);
        Ok(self
            .bodies
            .iter()
            .zip(&points.centers)
            .map(|(b, c)| b.mass * self.gravity * c.z)
            .sum())
    }

    /// Kinetic energy K = qdot^T D(q) qdot / 2 (eq 2.44) \[J\].
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn kinetic_energy(
        &self,
        joints: &Vector4<f64>,
        rates: &Vector4<f64>,
    ) -> Result<f64, Error> {
        check_finite("rates", rates)?;
        Ok(0.5 * rates.dot(&(self.mass_matrix(joints)? * rates)))
    }

    /// The inertia matrix D(q) = sum m J_v^T J_v + J_w^T R I R^T J_w (eq 2.43) [kg m^2].
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn mass_matrix(&self, joints: &Vector4<f64>) -> Result<Matrix4<f64>, Error> {
        check_finite("joints", joints)?;
        let points = self.points(joints);
        Ok(self.mass_matrix_at(&points))
    }

    #[inline]
    fn mass_matrix_at(&self, points: &Points) -> Matrix4<f64> {
        let mut d = Matrix4::zeros();
        for (body, center) in self.bodies.iter().zip(&points.centers) {
            let jv = linear_jacobian(&points.origins, center, body.link);
            let jw = angular_row(body.link);
            d += jv.transpose() * jv * body.mass + jw * jw.transpose() * body.inertia;
        }
        d
    }

    /// The partial derivatives dD/dq_k, k = 1..4 (index k - 1) [kg m^2/rad], exact: for a planar chain
    /// d/dq_k of column j of J_v of a point p is -(p - o_max(j,k)), the axis y being perpendicular to
    /// the plane.
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn mass_matrix_partials(&self, joints: &Vector4<f64>) -> Result<[Matrix4<f64>; 4], Error> {
        check_finite("joints", joints)?;
        Ok(self.partials_at(&self.points(joints)))
    }

    #[inline]
    fn partials_at(&self, points: &Points) -> [Matrix4<f64>; 4] {
        let mut partials = [Matrix4::zeros(); 4];
        for (body, center) in self.bodies.iter().zip(&points.centers) {
            let jv = linear_jacobian(&points.origins, center, body.link);
            for (k, partial) in partials.iter_mut().enumerate().take(body.link) {
                let mut djv = Matrix3x4::zeros();
                for j in 0..body.link {
                    djv.set_column(j, &(points.origins[j.max(k)] - center));
                }
                let product = djv.transpose() * jv * body.mass;
                *partial += product + product.transpose();
            }
        }
        partials
    }

    /// The Christoffel matrix C(q, qdot) with c_kj = sum_i c_ijk qdot_i and
    /// c_ijk = (dd_kj/dq_i + dd_ki/dq_j - dd_ij/dq_k) / 2 (eqs 2.53, 2.55) [kg m^2/s].
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn coriolis_matrix(
        &self,
        joints: &Vector4<f64>,
        rates: &Vector4<f64>,
    ) -> Result<Matrix4<f64>, Error> {
        check_finite("joints", joints)?;
        check_finite("rates", rates)?;
        Ok(christoffel(&self.partials_at(&self.points(joints)), rates))
    }

    /// The gravity vector g(q) = dP/dq (eqs 2.56-2.57) [N m]: the torques that hold the arm still.
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn gravity_torques(&self, joints: &Vector4<f64>) -> Result<Vector4<f64>, Error> {
        check_finite("joints", joints)?;
        Ok(self.gravity_at(&self.points(joints)))
    }

    #[inline]
    fn gravity_at(&self, points: &Points) -> Vector4<f64> {
        // dz/dq_j of a point p on a later link: the z component of y x (p - o_j), that is -(p - o_j).x.
        let mut g = Vector4::zeros();
        for (body, center) in self.bodies.iter().zip(&points.centers) {
            let weight = body.mass * self.gravity;
            for (j, origin) in points.origins.iter().enumerate().take(body.link) {
                g[j] -= weight * (center.x - origin.x);
            }
        }
        g
    }

    /// Joint torques tau = D(q) qddot + C(q, qdot) qdot + g(q) (eq 2.54) [N m].
    ///
    /// # Errors
    /// [`Error::NonFinite`].
    pub fn joint_torques(
        &self,
        joints: &Vector4<f64>,
        rates: &Vector4<f64>,
        accelerations: &Vector4<f64>,
    ) -> Result<Vector4<f64>, Error> {
        check_finite("joints", joints)?;
        check_finite("rates", rates)?;
        check_finite("accelerations", accelerations)?;
        let points = self.points(joints);
        let d = self.mass_matrix_at(&points);
        let c = christoffel(&self.partials_at(&points), rates);
        Ok(d * accelerations + c * rates + self.gravity_at(&points))
    }

    /// Forward dynamics: qddot = D^-1 (tau - C qdot - g) [rad/s^2].
    ///
    /// # Errors
    /// [`Error::NonFinite`]; [`Error::SingularInertia`] for a massless arm.
    pub fn joint_accelerations(
        &self,
        joints: &Vector4<f64>,
        rates: &Vector4<f64>,
        torques: &Vector4<f64>,
    ) -> Result<Vector4<f64>, Error> {
        check_finite("joints", joints)?;
        check_finite("rates", rates)?;
        check_finite("torques", torques)?;
        let points = self.points(joints);
        let d = self.mass_matrix_at(&points);
        let c = christoffel(&self.partials_at(&points), rates);
        let rhs = torques - c * rates - self.gravity_at(&points);
        d.cholesky()
            .map(|ch| ch.solve(&rhs))
            .ok_or(Error::SingularInertia {
                joints: [joints[0], joints[1], joints[2], joints[3]],
            })
    }

    /// F_ext = xi^T tau (eq 3.51): the cylinder forces equivalent to joint torques, by the power
    /// balance tau^T qdot = F^T Ldot (eqs 3.49-3.50) \[N\].
    #[must_use]
    pub fn cylinder_forces(xi: &Matrix4<f64>, torques: &Vector4<f64>) -> Vector4<f64> {
        xi.transpose() * torques
    }

    /// g_tilde(L) = xi^T g(f(L)) (eq 3.55's gravity term): the cylinder forces that hold the arm still
    /// at cylinder lengths L \[N\]. This is the external force of the thesis's plant.
    ///
    /// # Errors
    /// As [`Robot::evaluate`].
    pub fn gravity_cylinder_forces(&self, lengths: &Vector4<f64>) -> Result<Vector4<f64>, Error> {
        let (joints, xi) = self.robot.joints_and_xi(lengths)?;
        Ok(xi.transpose() * self.gravity_at(&self.points(&joints)))
    }

    /// The cylinder-space dynamics at lengths L and velocities L' (eqs 3.52-3.55).
    ///
    /// # Errors
    /// As [`Robot::evaluate`]; [`Error::NonFinite`] for non-finite rates.
    pub fn cylinder_space(
        &self,
        lengths: &Vector4<f64>,
        rates: &Vector4<f64>,
    ) -> Result<CylinderDynamics, Error> {
        let state = self.robot.evaluate(lengths)?;
        let xi_rate = self.robot.xi_rate(lengths, rates)?;
        let xi = state.xi;
        let points = self.points(&state.joints);
        let d = self.mass_matrix_at(&points);
        let joint_rates = xi * rates;
        let c = christoffel(&self.partials_at(&points), &joint_rates);
        let xi_t = xi.transpose();
        Ok(CylinderDynamics {
            state,
            xi_rate,
            mass: xi_t * d * xi,
            coriolis: xi_t * (d * xi_rate + c * xi),
            gravity: xi_t * self.gravity_at(&points),
        })
    }

    /// The cylinder forces of eq 3.55 for lengths L, velocities L' and accelerations L'' \[N\]:
    /// D_tilde L'' + C_tilde L' + g_tilde.
    ///
    /// # Errors
    /// As [`Dynamics::cylinder_space`].
    pub fn cylinder_forces_full(
        &self,
        lengths: &Vector4<f64>,
        rates: &Vector4<f64>,
        accelerations: &Vector4<f64>,
    ) -> Result<Vector4<f64>, Error> {
        check_finite("accelerations", accelerations)?;
        let m = self.cylinder_space(lengths, rates)?;
        Ok(m.mass * accelerations + m.coriolis * rates + m.gravity)
    }

    /// The largest gravity-holding cylinder forces over a regular grid of `per_axis^4` configurations
    /// of the cylinder box (stroke ends included).
    ///
    /// # Errors
    /// [`Error::Invalid`] for `per_axis < 2`; kinematic errors are passed on.
    pub fn gravity_envelope(&self, per_axis: usize) -> Result<GravityEnvelope, Error> {
        if per_axis < 2 {
            return Err(Error::Invalid {
                name: "per_axis",
                value: per_axis.to_string(),
                reason: "at least 2 samples per cylinder",
            });
        }
        let samples = arm_kinematics::workspace::sample_box(&self.robot, per_axis)?;
        let mut max_compression = [(0.0, Vector4::zeros()); 4];
        let mut max_tension = [(0.0, Vector4::zeros()); 4];
        for sample in &samples {
            let forces = self.gravity_cylinder_forces(&sample.lengths)?;
            for i in 0..4 {
                if forces[i] > max_compression[i].0 {
                    max_compression[i] = (forces[i], sample.lengths);
                }
                if -forces[i] > max_tension[i].0 {
                    max_tension[i] = (-forces[i], sample.lengths);
                }
            }
        }
        Ok(GravityEnvelope {
            max_compression,
            max_tension,
            samples: samples.len(),
        })
    }
}

/// C from the partial derivatives of D (eqs 2.53, 2.55).
#[inline]
fn christoffel(partials: &[Matrix4<f64>; 4], rates: &Vector4<f64>) -> Matrix4<f64> {
    let mut c = Matrix4::zeros();
    for k in 0..4 {
        for j in 0..4 {
            let mut sum = 0.0;
            for i in 0..4 {
                sum += 0.5
                    * (partials[i][(k, j)] + partials[j][(k, i)] - partials[k][(i, j)])
                    * rates[i];
            }
            c[(k, j)] = sum;
        }
    }
    c
}
