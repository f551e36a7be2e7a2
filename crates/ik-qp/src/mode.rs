//! The three control modes of section 3.5.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// How the operator's three joystick axes are read (thesis section 3.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ControlMode {
    /// Control of all task coordinates (x, z, pitch) in the base frame. The thesis's square uses it.
    #[default]
    AllTaskDof,
    /// Control of the linear coordinates (x, z) in the base frame, pitch free: the pitch row of the
    /// Jacobian is dropped from the objective (its null space grows to two dimensions), the pitch
    /// command is ignored and the pitch reference follows the measured pitch. The pitch box and
    /// pitch velocity limit still hold.
    LinearPitchFree,
    /// Control of all task coordinates with the linear command given in the tool frame: `(u, w)`
    /// along the tool's own x and z axes, rotated into the base frame by the reference pitch; the
    /// pitch rate is the same in both frames (planar rotation).
    ToolFrame,
}

impl ControlMode {
    /// The diagonal task selection `S`: which rows of `J_bar` enter the objective.
    pub fn task_selection(self) -> Vector3<f64> {
        match self {
            ControlMode::AllTaskDof | ControlMode::ToolFrame => Vector3::new(1.0, 1.0, 1.0),
            ControlMode::LinearPitchFree => Vector3::new(1.0, 1.0, 0.0),
        }
    }

    /// The operator command `(x, z, pitch)` rates in this mode's frame, expressed in the base
    /// frame, given the tool pitch \[rad\].
    ///
    /// Pitch follows `arm-kinematics`: joint axes along the base +y axis (x forward, z up), pitch
    /// the tool's rotation about +y, positive when the tool points below the forward horizontal.
    /// The tool axes in the base XZ plane are therefore `x_tool = (cos p, -sin p)` and
    /// `z_tool = (sin p, cos p)` (the planar part of the rotation `R_y(p)`), and a tool-frame
    /// command `(u, w, pitch_rate)` is `(u cos p + w sin p, -u sin p + w cos p, pitch_rate)` in
    /// the base frame.
    pub fn command_to_base(self, command: &Vector3<f64>, pitch: f64) -> Vector3<f64> {
        match self {
            ControlMode::AllTaskDof => *command,
            ControlMode::LinearPitchFree => Vector3::new(command[0], command[1], 0.0),
            ControlMode::ToolFrame => {
                let (sin, cos) = pitch.sin_cos();
                Vector3::new(
                    cos * command[0] + sin * command[1],
                    -sin * command[0] + cos * command[1],
                    command[2],
                )
            }
        }
    }
}

/// How the MPC horizon references are produced (section 3.5, "Reference generation").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum HorizonMode {
    /// Solve the IK once and integrate its cylinder velocity over the N steps (the thesis's
    /// choice): constant flow targets, linearly growing length targets.
    #[default]
    Integrate,
    /// Re-solve the IK at every horizon step with the kinematics evaluated at the predicted
    /// lengths and the reference at that step (the thesis's alternative, N - 1 extra QPs); meant
    /// for predefined trajectories.
    Resolve,
}
