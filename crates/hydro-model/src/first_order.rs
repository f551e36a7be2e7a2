//! The first-order control model of one cylinder (eqs 3.24-3.26): the piston velocity is the
//! valve flow over the scheduled area, and the valve flow follows its reference with the valve
//! time constant.
//!
//! `mpc-core` knows nothing of this crate: the harness takes the continuous pair (A_c, B_c)
//! from here (per cylinder, [`FirstOrderModel::continuous`], or for all cylinders at once,
//! [`write_block_diagonal`]) and hands the matrices over.

use nalgebra::{DMatrix, Matrix2, Vector2};

use crate::error::{Error, Result, positive};
use crate::params::ActuatorParameters;

/// State of the first-order model: piston position x_c \[m\] and valve flow Q_v [m^3/s].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FirstOrderState {
    /// Piston position x_c \[m\].
    pub position: f64,
    /// Valve flow Q_v [m^3/s]; positive extends (into the cap side), negative retracts.
    pub valve_flow: f64,
}

/// Parameters of the first-order model of one cylinder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirstOrderModel {
    /// Cap-side area A_C1 [m^2].
    pub cap_area: f64,
    /// Area ratio A_r = A_C2 / A_C1 [-]; the retracting area is A_C1 A_r.
    pub area_ratio: f64,
    /// Valve time constant tau_v \[s\].
    pub valve_time_constant: f64,
}

impl FirstOrderModel {
    /// A validated model; errors name the field.
    pub fn new(cap_area: f64, area_ratio: f64, valve_time_constant: f64) -> Result<Self> {
        positive("cap_area", cap_area)?;
        positive("area_ratio", area_ratio)?;
        if area_ratio >= 1.0 {
            return Err(Error::InvalidParameter {
                field: "area_ratio".into(),
                value: area_ratio,
                reason: "must be < 1".into(),
            });
        }
        positive("valve_time_constant", valve_time_constant)?;
        Ok(Self {
            cap_area,
            area_ratio,
            valve_time_constant,
        })
    }

    /// The model of an actuator of the nonlinear plant (its A_C1, A_C2 / A_C1 and tau_v).
    pub fn from_actuator(actuator: &ActuatorParameters) -> Self {
        Self {
            cap_area: actuator.cylinder.cap_area,
            area_ratio: actuator.cylinder.area_ratio(),
            valve_time_constant: actuator.valve.time_constant,
        }
    }

    /// The scheduled area A_c of eq 3.24: A_C1 for Q_v >= 0, A_C1 A_r for Q_v < 0 [m^2].
    pub fn scheduled_area(&self, valve_flow: f64) -> f64 {
        if valve_flow >= 0.0 {
            self.cap_area
        } else {
            self.cap_area * self.area_ratio
        }
    }

    /// The continuous state-space pair of eq 3.26 for the state (x_c, Q_v) and input Q_v,ref,
    /// with the area scheduled on the sign of `valve_flow` (eq 3.24):
    /// `A_c = [[0, 1/A_c], [0, -1/tau_v]]`, `B_c = [0, 1/tau_v]^T`.
    pub fn continuous(&self, valve_flow: f64) -> (Matrix2<f64>, Vector2<f64>) {
        let inv_tau = 1.0 / self.valve_time_constant;
        let a = Matrix2::new(0.0, 1.0 / self.scheduled_area(valve_flow), 0.0, -inv_tau);
        (a, Vector2::new(0.0, inv_tau))
    }

    /// Time derivative of the state (eqs 3.24-3.25).
    pub fn derivative(&self, state: FirstOrderState, flow_reference: f64) -> FirstOrderState {
        FirstOrderState {
            position: state.valve_flow / self.scheduled_area(state.valve_flow),
            valve_flow: (flow_reference - state.valve_flow) / self.valve_time_constant,
        }
    }

    /// The exact solution over `duration` seconds with `flow_reference` held:
    /// Q_v(t) = Q_ref + (Q_0 - Q_ref) e^(-t / tau_v), and x_c integrates Q_v / A_c piecewise,
    /// split at the instant Q_v changes sign so that each piece uses its own scheduled area.
    pub fn step_exact(
        &self,
        state: FirstOrderState,
        flow_reference: f64,
        duration: f64,
    ) -> FirstOrderState {
        let tau = self.valve_time_constant;
        let (q0, qr) = (state.valve_flow, flow_reference);
        let integral = |t: f64| qr * t + (q0 - qr) * tau * (-(-t / tau).exp_m1());
        let flow_at = |t: f64| qr + (q0 - qr) * (-t / tau).exp();
        let crossing = if q0 != 0.0 && qr != 0.0 && q0.signum() != qr.signum() {
            let t = tau * ((qr - q0) / qr).ln();
            (t < duration).then_some(t)
        } else {
            None
        };
        let position = match crossing {
            Some(t) => {
                state.position
                    + integral(t) / self.scheduled_area(q0)
                    + (integral(duration) - integral(t)) / self.scheduled_area(qr)
            }
            None => {
                // one sign over the whole interval: the sign the flow has in its interior
                let mid = flow_at(0.5 * duration);
                state.position + integral(duration) / self.scheduled_area(mid)
            }
        };
        FirstOrderState {
            position,
            valve_flow: flow_at(duration),
        }
    }
}

/// Writes the continuous pair of N cylinders into `a` (2N x 2N) and `b` (2N x N), with the
/// thesis's state order x = (x_c,1 .. x_c,N, Q_v,1 .. Q_v,N) and input u = (Q_v,ref,1 ..
/// Q_v,ref,N); each cylinder's area is scheduled on the sign of `valve_flows[i]`.
/// Nothing is allocated: the matrices must already have their sizes.
pub fn write_block_diagonal(
    models: &[FirstOrderModel],
    valve_flows: &[f64],
    a: &mut DMatrix<f64>,
    b: &mut DMatrix<f64>,
) -> Result<()> {
    let n = models.len();
    if valve_flows.len() != n {
        return Err(Error::InvalidInput {
            field: "valve_flows".into(),
            value: valve_flows.len() as f64,
            reason: "one flow per model is needed",
        });
    }
    if a.shape() != (2 * n, 2 * n) || b.shape() != (2 * n, n) {
        return Err(Error::InvalidInput {
            field: "a/b".into(),
            value: a.nrows() as f64,
            reason: "a must be 2N x 2N and b 2N x N",
        });
    }
    a.fill(0.0);
    b.fill(0.0);
    for (i, (m, q)) in models.iter().zip(valve_flows).enumerate() {
        let inv_tau = 1.0 / m.valve_time_constant;
        a[(i, n + i)] = 1.0 / m.scheduled_area(*q);
        a[(n + i, n + i)] = -inv_tau;
        b[(n + i, i)] = inv_tau;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn model() -> FirstOrderModel {
        FirstOrderModel::from_actuator(&ActuatorParameters::default())
    }

    /// Reference: many small RK4 steps of the hybrid ODE.
    fn rk4(
        m: &FirstOrderModel,
        mut s: FirstOrderState,
        qr: f64,
        duration: f64,
        steps: usize,
    ) -> FirstOrderState {
        let h = duration / steps as f64;
        for _ in 0..steps {
            let add = |s: FirstOrderState, d: FirstOrderState, k: f64| FirstOrderState {
                position: s.position + k * d.position,
                valve_flow: s.valve_flow + k * d.valve_flow,
            };
            let k1 = m.derivative(s, qr);
            let k2 = m.derivative(add(s, k1, 0.5 * h), qr);
            let k3 = m.derivative(add(s, k2, 0.5 * h), qr);
            let k4 = m.derivative(add(s, k3, h), qr);
            s.position +=
                h / 6.0 * (k1.position + 2.0 * k2.position + 2.0 * k3.position + k4.position);
            s.valve_flow += h / 6.0
                * (k1.valve_flow + 2.0 * k2.valve_flow + 2.0 * k3.valve_flow + k4.valve_flow);
        }
        s
    }

    #[test]
    fn matrices_follow_eq_3_26_with_scheduled_area() {
        let m = model();
        let (a, b) = m.continuous(1e-4);
        assert_eq!(a[(0, 1)], 1.0 / 1.963e-3);
        assert_eq!(a[(1, 1)], -1.0 / 0.125);
        assert_eq!(b[1], 1.0 / 0.125);
        let (a, _) = m.continuous(-1e-4);
        assert!((a[(0, 1)] - 1.0 / 1.348e-3).abs() < 1e-9);
        let mut big_a = DMatrix::zeros(4, 4);
        let mut big_b = DMatrix::zeros(4, 2);
        write_block_diagonal(&[m, m], &[1e-4, -1e-4], &mut big_a, &mut big_b).expect("sizes");
        assert_eq!(big_a[(0, 2)], 1.0 / 1.963e-3);
        assert!((big_a[(1, 3)] - 1.0 / 1.348e-3).abs() < 1e-9);
        assert_eq!(big_b[(3, 1)], 8.0);
        assert!(write_block_diagonal(&[m], &[0.0, 0.0], &mut big_a, &mut big_b).is_err());
    }

    #[test]
    fn validation_names_the_field() {
        let e = FirstOrderModel::new(1e-3, 1.2, 0.1).expect_err("must be rejected");
        assert!(e.to_string().contains("area_ratio"), "{e}");
    }

    proptest! {
        #[test]
        fn exact_step_matches_fine_rk4(q0 in -3e-4f64..3e-4, qr in -3e-4f64..3e-4, h in 1e-3f64..0.5) {
            let m = model();
            let s0 = FirstOrderState { position: 0.1, valve_flow: q0 };
            let exact = m.step_exact(s0, qr, h);
            let fine = rk4(&m, s0, qr, h, 20_000);
            // RK4 across the area switch is first-order accurate near the crossing only
            prop_assert!((exact.position - fine.position).abs() < 1e-7 + 1e-4 * (exact.position - 0.1).abs());
            prop_assert!((exact.valve_flow - fine.valve_flow).abs() < 1e-12);
        }

        #[test]
        fn exact_steps_compose(q0 in -3e-4f64..3e-4, qr in -3e-4f64..3e-4, h1 in 1e-3f64..0.3, h2 in 1e-3f64..0.3) {
            let m = model();
            let s0 = FirstOrderState { position: 0.1, valve_flow: q0 };
            let two = m.step_exact(m.step_exact(s0, qr, h1), qr, h2);
            let one = m.step_exact(s0, qr, h1 + h2);
            prop_assert!((two.position - one.position).abs() < 1e-12);
            prop_assert!((two.valve_flow - one.valve_flow).abs() < 1e-15);
        }
    }
}
