//! Kinematics of the four-link hydraulic manipulator (a DXR-class demolition robot with its swing
//! joint disabled, so the arm works in the XZ plane).
//!
//! What it does: reads and validates a robot description (RON, `scenarios/robot/`), computes the DH
//! forward kinematics (eqs 2.19-2.20, Table 2.1 without the swing link), the geometric Jacobian
//! (eq 2.26) and the planar task (x, z, pitch) with its 3 x 4 Jacobian, and maps between cylinder
//! lengths L and joint angles q through the linkages of section 3.3.2: triangle linkages
//! (eqs 3.33-3.37), the coupled joint 2 whose cylinder sits on the base (eqs 3.38-3.41), the tool
//! four-bar of joint 4 (eqs 3.42-3.47), xi = dq/dL, d(xi)/dt and J_bar = J xi (eq 3.48). Corrected
//! here: eq 3.33 (the missing factor c), eq 3.37 (its sign belongs to eq 3.34's sense), eq 3.39 (atan2
//! instead of an ambiguous arcsin), eq 3.41 (inherits 3.37's sign), eqs 3.44-3.45 (delta, not h).
//! `docs/robot.md` has the derivations; the tests check every map against finite differences, the
//! printed eqs 3.41 and 3.47, and independently drawn pin geometry.
//!
//! Main types: [`Robot`] (validated description and all maps; [`Robot::default_machine`] is the
//! bundled `scenarios/robot/dxr.ron`), [`ArmState`] (everything at one configuration, from
//! [`Robot::evaluate`]), [`RobotDescription`] (the file format), [`Error`]. The [`workspace`] module
//! samples the reachable set and solves position-level inverse kinematics. The [`balance`] module
//! gives the whole machine's centre of mass (arm, tool, payload and the [`Chassis`] of the
//! description), its derivative in L and the tipping margin over the support polygon
//! ([`Robot::balance`]; thesis 6.2).
//!
//! Conventions: SI units (m, rad, kg). x forward from the swing axis, z up, joint axes along +y, so
//! a positive joint angle turns its link clockwise in a picture with x to the right and z up
//! (downward). The tool pitch is q_1 + q_2 + q_3 + q_4: the angle of the tool below the forward
//! horizontal.
//!
//! ```
//! use arm_kinematics::Robot;
//! let robot = Robot::default_machine();
//! let state = robot.evaluate(&robot.home_lengths()).expect("home is inside the linkage domain");
//! assert!(state.pose.x > 1.0);
//! ```

pub mod balance;
mod description;
mod error;
mod linkage;
mod real;
mod robot;
pub mod workspace;

/// The linear-algebra crate of this API (its vector and matrix types), re-exported so that users
/// name the same version.
pub use nalgebra;

pub use balance::Balance;
pub use description::{
    Base, Body, CenterOfMass, Chassis, CoupledLinkage, DEFAULT_GRAVITY, Joint2Linkage, Link,
    Linkages, RobotDescription, RotationSense, ToolLinkage, TriangleLinkage,
};
pub use error::Error;
pub use robot::{
    ArmState, DEFAULT_MACHINE_RON, LinkageMargins, MIN_LINKAGE_ANGLE, RigidBody, Robot, Skeleton,
    ToolMargins,
};
