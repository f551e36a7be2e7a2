//! The plant as diffsol's and ROS34PW2's equations: the SI model with its inputs held over the
//! interval, on states scaled to order one, with its work space ([`PlantEquations`]).

use std::cell::RefCell;

use diffsol::{
    ConstantOp, Matrix, NalgebraContext, NonLinearOp, NonLinearOpJacobian, OdeEquations,
    OdeEquationsRef, Op, ParameterisedOp, UnitCallable, Vector, VectorCommon,
};

use super::{Mat, Vec64};
use crate::model::{HydraulicModel, Inputs, Scratch};
use crate::rosenbrock;

/// Work space of the equations (the solver calls them through `&self`).
#[derive(Debug)]
pub(super) struct Work {
    pub(super) x: Vec<f64>,
    pub(super) dx: Vec<f64>,
    pub(super) jac: Vec<f64>,
    pub(super) scratch: Scratch,
}

/// The plant as diffsol equations: SI model, inputs held over the interval, state scaling.
pub(super) struct PlantEquations {
    pub(super) model: HydraulicModel,
    pub(super) inputs: Inputs,
    pub(super) scales: Vec<f64>,
    /// `1 / scales`: the slope is scaled by one product per entry.
    pub(super) inverse_scales: Vec<f64>,
    /// `scales[col] / scales[row]` at `col * n + row`: the scaling of the Jacobian as one
    /// product per entry ([`IntegrationMethod::Ros34Pw2`] only; diffsol's path divides).
    pub(super) jacobian_scales: Vec<f64>,
    pub(super) initial: Vec<f64>,
    pub(super) work: RefCell<Work>,
    pub(super) ctx: NalgebraContext,
}

impl PlantEquations {
    fn eval_rhs(&self, y: &[f64], out: &mut [f64]) {
        let mut work = self.work.borrow_mut();
        let Work { x, dx, scratch, .. } = &mut *work;
        for ((x, y), s) in x.iter_mut().zip(y).zip(&self.scales) {
            *x = y * s;
        }
        self.model.rhs(x, &self.inputs, dx, scratch);
        for ((o, d), s) in out.iter_mut().zip(dx.iter()).zip(&self.inverse_scales) {
            *o = d * s;
        }
    }

    /// Scaled Jacobian `S^-1 J S` into the column-major slice `out` (n * n).
    fn eval_jacobian(&self, y: &[f64], out: &mut [f64]) {
        let n = self.scales.len();
        let mut work = self.work.borrow_mut();
        let Work {
            x, jac, scratch, ..
        } = &mut *work;
        for ((x, y), s) in x.iter_mut().zip(y).zip(&self.scales) {
            *x = y * s;
        }
        self.model.jacobian(x, &self.inputs, jac, scratch);
        for col in 0..n {
            for row in 0..n {
                out[col * n + row] = jac[col * n + row] * self.scales[col] / self.scales[row];
            }
        }
    }
}

pub(super) struct PlantRhs<'a> {
    eqn: &'a PlantEquations,
}

pub(super) struct PlantInit<'a> {
    eqn: &'a PlantEquations,
}

macro_rules! plant_op {
    ($name:ident) => {
        impl Op for $name<'_> {
            type T = f64;
            type V = Vec64;
            type M = Mat;
            type C = NalgebraContext;
            fn context(&self) -> &Self::C {
                &self.eqn.ctx
            }
            fn nstates(&self) -> usize {
                self.eqn.scales.len()
            }
            fn nout(&self) -> usize {
                self.eqn.scales.len()
            }
            fn nparams(&self) -> usize {
                0
            }
        }
    };
}
plant_op!(PlantRhs);
plant_op!(PlantInit);

impl Op for PlantEquations {
    type T = f64;
    type V = Vec64;
    type M = Mat;
    type C = NalgebraContext;
    fn context(&self) -> &Self::C {
        &self.ctx
    }
    fn nstates(&self) -> usize {
        self.scales.len()
    }
    fn nout(&self) -> usize {
        self.scales.len()
    }
    fn nparams(&self) -> usize {
        0
    }
}

impl NonLinearOp for PlantRhs<'_> {
    fn call_inplace(&self, x: &Vec64, _t: f64, y: &mut Vec64) {
        self.eqn
            .eval_rhs(x.inner().as_slice(), y.inner_mut().as_mut_slice());
    }
}

impl NonLinearOpJacobian for PlantRhs<'_> {
    fn jac_mul_inplace(&self, x: &Vec64, _t: f64, v: &Vec64, y: &mut Vec64) {
        let n = self.eqn.scales.len();
        let mut jac = vec![0.0; n * n];
        self.eqn.eval_jacobian(x.inner().as_slice(), &mut jac);
        let v = v.inner().as_slice();
        let y = y.inner_mut().as_mut_slice();
        for (row, out) in y.iter_mut().enumerate() {
            *out = (0..n).map(|col| jac[col * n + row] * v[col]).sum();
        }
    }

    fn jacobian_inplace(&self, x: &Vec64, _t: f64, y: &mut Mat) {
        self.eqn
            .eval_jacobian(x.inner().as_slice(), y.inner_mut().as_mut_slice());
    }
}

impl ConstantOp for PlantInit<'_> {
    fn call_inplace(&self, _t: f64, y: &mut Vec64) {
        y.inner_mut()
            .as_mut_slice()
            .copy_from_slice(&self.eqn.initial);
    }
}

impl<'a> OdeEquationsRef<'a> for PlantEquations {
    type Mass = ParameterisedOp<'a, UnitCallable<Mat>>;
    type Rhs = PlantRhs<'a>;
    type Root = ParameterisedOp<'a, UnitCallable<Mat>>;
    type Init = PlantInit<'a>;
    type Out = ParameterisedOp<'a, UnitCallable<Mat>>;
    type Reset = ParameterisedOp<'a, UnitCallable<Mat>>;
}

impl OdeEquations for PlantEquations {
    fn rhs(&self) -> PlantRhs<'_> {
        PlantRhs { eqn: self }
    }
    fn mass(&self) -> Option<<Self as OdeEquationsRef<'_>>::Mass> {
        None
    }
    fn root(&self) -> Option<<Self as OdeEquationsRef<'_>>::Root> {
        None
    }
    fn out(&self) -> Option<<Self as OdeEquationsRef<'_>>::Out> {
        None
    }
    fn init(&self) -> PlantInit<'_> {
        PlantInit { eqn: self }
    }
    fn set_params(&mut self, _p: &Vec64) {}
    fn get_params(&self, _p: &mut Vec64) {}
}

impl rosenbrock::Equations for PlantEquations {
    fn rhs(&self, y: &[f64], out: &mut [f64]) {
        self.eval_rhs(y, out);
    }
    fn jacobian(&self, y: &[f64], out: &mut [f64]) {
        let mut work = self.work.borrow_mut();
        let Work { x, scratch, .. } = &mut *work;
        for ((x, y), s) in x.iter_mut().zip(y).zip(&self.scales) {
            *x = y * s;
        }
        self.model.jacobian(x, &self.inputs, out, scratch);
        for (j, s) in out.iter_mut().zip(&self.jacobian_scales) {
            *j *= s;
        }
    }
    /// A cylinder's five states couple to another's only through the pump's two (and the
    /// rigid load's velocities, which the entry-by-entry check then finds).
    fn blocks(&self) -> Option<(usize, usize)> {
        Some((crate::model::CYLINDER_STATES, self.model.actuator_count()))
    }
}
