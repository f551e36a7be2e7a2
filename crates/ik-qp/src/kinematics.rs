//! [`CylinderKinematics`] for the manipulator of `arm-kinematics`.

use arm_kinematics::Robot;
use nalgebra::{Matrix3x4, Vector3, Vector4};

use crate::Error;
use crate::controller::CylinderKinematics;

impl CylinderKinematics for Robot {
    fn cylinder_min(&self) -> Vector4<f64> {
        Robot::cylinder_min(self)
    }

    fn cylinder_max(&self) -> Vector4<f64> {
        Robot::cylinder_max(self)
    }

    /// The pose and `J_bar = J xi` of [`Robot::evaluate`] (eq 3.48).
    fn pose_and_jacobian(
        &self,
        lengths: &Vector4<f64>,
    ) -> Result<(Vector3<f64>, Matrix3x4<f64>), Error> {
        let state = self.evaluate(lengths).map_err(|error| Error::Kinematics {
            lengths: [lengths[0], lengths[1], lengths[2], lengths[3]],
            message: error.to_string(),
        })?;
        Ok((state.pose, state.cylinder_jacobian))
    }

    /// `(x_com - x_c) d x_com / dL` from [`Robot::balance`] (chassis, arm, tool, `payload`).
    fn balance_gradient(
        &self,
        lengths: &Vector4<f64>,
        payload: f64,
    ) -> Result<Vector4<f64>, Error> {
        let balance = self
            .balance(lengths, payload)
            .map_err(|error| Error::Kinematics {
                lengths: [lengths[0], lengths[1], lengths[2], lengths[3]],
                message: error.to_string(),
            })?;
        Ok(balance.gradient * (balance.centre_of_mass[0] - balance.central_x))
    }
}
