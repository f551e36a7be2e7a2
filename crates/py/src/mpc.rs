//! `Mpc` and `MpcResult`: `mpc-core`'s controller from Python, in the style of OSQP's
//! interface (set up once, `update` in place, `solve`).

use mpc_core::{
    Backend, Error as MpcError, Fallback, Limits, Mpc, MpcConfig, SlackPenalty, SolveStatus,
    SolverSettings, Weight,
};
use numpy::{PyArray1, PyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{
    array, bad, dmatrix, finite, mat, matrix, number, rust_error, shape_text, shaped, vec1, vector,
};

/// A weight: a number (a multiple of the identity), a vector (a diagonal) or a matrix.
fn weight(name: &'static str, value: &Bound<'_, PyAny>, dimension: usize) -> PyResult<Weight> {
    let a = array(name, value)?;
    finite(name, &a.shape, &a.data)?;
    match a.shape.as_slice() {
        [] => Ok(Weight::Scalar(a.data[0])),
        [n] if *n == dimension => Ok(Weight::Diagonal(a.data)),
        [r, c] if *r == dimension && *c == dimension => Ok(Weight::Matrix(
            a.data.chunks(dimension).map(<[f64]>::to_vec).collect(),
        )),
        _ => Err(bad(
            name,
            format!(
                "expected a number, shape ({dimension},) or ({dimension}, {dimension}), got {}",
                shape_text(&a.shape)
            ),
        )),
    }
}

/// A bound vector of `dimension` entries; +-inf (or `None`) is no bound, NaN is refused.
fn bound(
    name: &str,
    value: Option<&Bound<'_, PyAny>>,
    dimension: usize,
    none: f64,
) -> PyResult<Vec<f64>> {
    let Some(value) = value.filter(|v| !v.is_none()) else {
        return Ok(vec![none; dimension]);
    };
    let a = array(name, value)?;
    if a.shape != [dimension] {
        return Err(bad(
            name,
            format!(
                "expected shape ({dimension},), got {}",
                shape_text(&a.shape)
            ),
        ));
    }
    if let Some(i) = a.data.iter().position(|v| v.is_nan()) {
        return Err(bad(name, format!("element [{i}] is NaN")));
    }
    Ok(a.data)
}

/// Limits from optional lower and upper vectors (`None` when both are absent).
fn limits(
    names: (&str, &str),
    lower: Option<&Bound<'_, PyAny>>,
    upper: Option<&Bound<'_, PyAny>>,
    dimension: usize,
) -> PyResult<Option<Limits>> {
    let given = |v: Option<&Bound<'_, PyAny>>| v.is_some_and(|v| !v.is_none());
    if !given(lower) && !given(upper) {
        return Ok(None);
    }
    Ok(Some(Limits::new(
        bound(names.0, lower, dimension, f64::NEG_INFINITY)?,
        bound(names.1, upper, dimension, f64::INFINITY)?,
    )))
}

fn backend(name: &str) -> PyResult<Backend> {
    match name {
        "auto" => Ok(Backend::Auto),
        "riccati" => Ok(Backend::Riccati),
        "active_set" => Ok(Backend::ActiveSet),
        "riccati_active_set" => Ok(Backend::RiccatiActiveSet),
        "clarabel" => Ok(Backend::Clarabel),
        other => Err(bad(
            "backend",
            format!(
                "'{other}' is not one of 'auto', 'riccati', 'active_set', 'riccati_active_set', 'clarabel'"
            ),
        )),
    }
}

fn fallback(value: &Bound<'_, PyAny>, m: usize) -> PyResult<Fallback> {
    if let Ok(name) = value.extract::<String>() {
        return match name.as_str() {
            "hold" => Ok(Fallback::Hold),
            "previous_input" => Ok(Fallback::PreviousInput),
            "shifted_plan" => Ok(Fallback::ShiftedPlan),
            other => Err(bad(
                "fallback",
                format!(
                    "'{other}' is not one of 'hold', 'previous_input', 'shifted_plan' or an input vector"
                ),
            )),
        };
    }
    Ok(Fallback::Constant(vector("fallback", value, m)?))
}

/// The name Python sees for a status.
fn status_name(status: SolveStatus) -> &'static str {
    match status {
        SolveStatus::NotRun => "not_run",
        SolveStatus::Solved => "solved",
        SolveStatus::ReducedAccuracy => "reduced_accuracy",
        SolveStatus::IterationLimit => "iteration_limit",
        SolveStatus::TimeLimit => "time_limit",
        SolveStatus::Infeasible => "infeasible",
        SolveStatus::NumericalError => "numerical_error",
        SolveStatus::InvalidData => "invalid_data",
    }
}

/// A linear MPC controller (thesis sections 2.4 and 3.4): mpc-core's `Mpc`.
///
/// Mpc(n, m, horizon, *, state_weight=1.0, input_weight=1.0, input_rate_weight=0.0,
///     terminal_weight=None, state_lower=None, state_upper=None, input_lower=None,
///     input_upper=None, total_input_limit=None, slack_quadratic=None, slack_linear=None,
///     backend="auto", tolerance=1e-8, max_iterations=100, time_limit=None,
///     fallback="hold")
///
/// Solves, for the model x_{k+1} = A_k x_k + B_k u_k from the measured x0 and the last applied
/// input u_prev, min sum_{k=1}^{N-1} |x_k - r_k|_Q^2 + |x_N - r_N|_P^2 + sum_k |u_k - v_k|_R^2
/// + |u_k - u_{k-1}|_S^2 + slack penalties, with soft state limits, hard input limits and
/// sum_i |u_{k,i}| <= total_input_limit. Weights are a number, a diagonal (vector) or a matrix;
/// limits are vectors with +-inf for no bound. `backend` is 'auto' (the default: the exact
/// active set where it applies, a positive slack_quadratic on every soft limit and at most 12
/// inputs with a total limit: 'active_set' up to 64 inputs over the horizon, horizon * m, and
/// 'riccati_active_set' beyond; else 'riccati'; the `backend` attribute tells which runs),
/// 'riccati' (interior point with a Riccati recursion), 'active_set' (exact dual active set on
/// the condensed problem), 'riccati_active_set' (the same on the stage-wise problem, linear in
/// the horizon per iteration) or 'clarabel'.
/// `fallback` is what a failed step returns: 'hold' (zero input), 'previous_input',
/// 'shifted_plan' or a constant input vector; it is always projected onto the input limits.
///
/// Every stage's model must be set (set_model or set_continuous_model) before solve; references
/// are zero until set. Only what changes needs setting again (update).
#[pyclass(name = "Mpc", module = "hydraulic_arm_control")]
pub struct PyMpc {
    mpc: Mpc,
    u: Vec<f64>,
}

impl PyMpc {
    fn n(&self) -> usize {
        self.mpc.state_dimension()
    }
    fn m(&self) -> usize {
        self.mpc.input_dimension()
    }
    fn horizon(&self) -> usize {
        self.mpc.horizon()
    }

    fn model(
        &mut self,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        stage: Option<usize>,
    ) -> PyResult<()> {
        let (n, m) = (self.n(), self.m());
        let a = matrix("a", a, n, n)?;
        let b = matrix("b", b, n, m)?;
        match stage {
            None => self.mpc.set_model(&a, &b),
            Some(k) => self.mpc.set_stage_model(k, &a, &b),
        }
        .map_err(rust_error)
    }

    fn reference(&mut self, value: &Bound<'_, PyAny>, stage: Option<usize>) -> PyResult<()> {
        let (n, horizon) = (self.n(), self.horizon());
        let a = array("reference", value)?;
        finite("reference", &a.shape, &a.data)?;
        match (a.shape.as_slice(), stage) {
            ([len], None) if *len == n => self.mpc.set_constant_reference(&a.data),
            ([len], Some(k)) if *len == n => self.mpc.set_reference(k, &a.data),
            ([rows, len], None) if *rows == horizon && *len == n => {
                self.mpc.set_reference_trajectory(&a.data)
            }
            _ => {
                return Err(bad(
                    "reference",
                    format!(
                        "expected shape ({n},) or, without a stage, ({horizon}, {n}); got {}",
                        shape_text(&a.shape)
                    ),
                ));
            }
        }
        .map_err(rust_error)
    }

    fn input_reference(&mut self, value: &Bound<'_, PyAny>, stage: Option<usize>) -> PyResult<()> {
        let (m, horizon) = (self.m(), self.horizon());
        let a = array("input_reference", value)?;
        finite("input_reference", &a.shape, &a.data)?;
        let result = match (a.shape.as_slice(), stage) {
            ([len], Some(k)) if *len == m => self.mpc.set_input_reference(k, &a.data),
            ([len], None) if *len == m => (0..horizon)
                .map(|k| self.mpc.set_input_reference(k, &a.data))
                .collect::<Result<Vec<()>, MpcError>>()
                .map(|_| ()),
            ([rows, len], None) if *rows == horizon && *len == m => (0..horizon)
                .map(|k| self.mpc.set_input_reference(k, &a.data[k * m..(k + 1) * m]))
                .collect::<Result<Vec<()>, MpcError>>()
                .map(|_| ()),
            _ => {
                return Err(bad(
                    "input_reference",
                    format!(
                        "expected shape ({m},) or, without a stage, ({horizon}, {m}); got {}",
                        shape_text(&a.shape)
                    ),
                ));
            }
        };
        result.map_err(rust_error)
    }

    fn step_data(
        &self,
        x0: &Bound<'_, PyAny>,
        u_prev: &Bound<'_, PyAny>,
    ) -> PyResult<(Vec<f64>, Vec<f64>)> {
        Ok((
            vector("x0", x0, self.n())?,
            vector("u_prev", u_prev, self.m())?,
        ))
    }
}

#[pymethods]
impl PyMpc {
    #[new]
    #[pyo3(signature = (
        n, m, horizon, *, state_weight=None, input_weight=None, input_rate_weight=None,
        terminal_weight=None, state_lower=None, state_upper=None, input_lower=None,
        input_upper=None, total_input_limit=None, slack_quadratic=None, slack_linear=None,
        backend="auto", tolerance=1e-8, max_iterations=100, time_limit=None, fallback=None,
    ))]
    fn new(
        n: usize,
        m: usize,
        horizon: usize,
        state_weight: Option<&Bound<'_, PyAny>>,
        input_weight: Option<&Bound<'_, PyAny>>,
        input_rate_weight: Option<&Bound<'_, PyAny>>,
        terminal_weight: Option<&Bound<'_, PyAny>>,
        state_lower: Option<&Bound<'_, PyAny>>,
        state_upper: Option<&Bound<'_, PyAny>>,
        input_lower: Option<&Bound<'_, PyAny>>,
        input_upper: Option<&Bound<'_, PyAny>>,
        total_input_limit: Option<f64>,
        slack_quadratic: Option<&Bound<'_, PyAny>>,
        slack_linear: Option<&Bound<'_, PyAny>>,
        backend: &str,
        tolerance: f64,
        max_iterations: u32,
        time_limit: Option<f64>,
        fallback: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let defaults = MpcConfig::new(n, m);
        let w = |name: &'static str, v: Option<&Bound<'_, PyAny>>, d: usize, default: Weight| {
            v.map_or(Ok(default), |v| weight(name, v, d))
        };
        let config = MpcConfig {
            horizon,
            state_weight: w(
                "state_weight",
                state_weight,
                n,
                defaults.state_weight.clone(),
            )?,
            input_weight: w(
                "input_weight",
                input_weight,
                m,
                defaults.input_weight.clone(),
            )?,
            input_rate_weight: w(
                "input_rate_weight",
                input_rate_weight,
                m,
                defaults.input_rate_weight.clone(),
            )?,
            terminal_weight: terminal_weight
                .map(|v| weight("terminal_weight", v, n))
                .transpose()?,
            state_limits: limits(("state_lower", "state_upper"), state_lower, state_upper, n)?,
            input_limits: limits(("input_lower", "input_upper"), input_lower, input_upper, m)?,
            total_input_limit: total_input_limit
                .map(|c| number("total_input_limit", c))
                .transpose()?,
            state_slack: SlackPenalty {
                quadratic: slack_quadratic
                    .map(|v| weight("slack_quadratic", v, n))
                    .transpose()?
                    .or(defaults.state_slack.quadratic.clone()),
                linear: slack_linear
                    .map(|v| weight("slack_linear", v, n))
                    .transpose()?
                    .or(defaults.state_slack.linear.clone()),
            },
            ..defaults
        };
        let settings = SolverSettings {
            backend: self::backend(backend)?,
            tolerance: number("tolerance", tolerance)?,
            max_iterations,
            time_limit: time_limit.map(|t| number("time_limit", t)).transpose()?,
            fallback: fallback.map_or(Ok(Fallback::Hold), |f| self::fallback(f, m))?,
            ..SolverSettings::default()
        };
        let mpc = Mpc::new(config, settings).map_err(rust_error)?;
        Ok(Self {
            mpc,
            u: vec![0.0; m],
        })
    }

    /// The state dimension n.
    #[getter]
    fn state_dimension(&self) -> usize {
        self.n()
    }

    /// The input dimension m.
    #[getter]
    fn input_dimension(&self) -> usize {
        self.m()
    }

    /// The backend that solves this controller's QPs: 'riccati', 'active_set',
    /// 'riccati_active_set' or 'clarabel' ('auto' resolved to the one it chose).
    #[getter]
    fn backend(&self) -> &'static str {
        match self.mpc.backend() {
            Backend::ActiveSet => "active_set",
            Backend::RiccatiActiveSet => "riccati_active_set",
            Backend::Clarabel => "clarabel",
            _ => "riccati",
        }
    }

    /// The horizon N.
    #[getter(horizon)]
    fn horizon_steps(&self) -> usize {
        self.horizon()
    }

    /// set_model(a, b, stage=None): the discrete model x_{k+1} = A x_k + B u_k of every stage,
    /// or of stage `stage` in 0..N; `a` is A (n, n), `b` is B (n, m).
    #[pyo3(signature = (a, b, stage=None))]
    fn set_model(
        &mut self,
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        stage: Option<usize>,
    ) -> PyResult<()> {
        self.model(a, b, stage)
    }

    /// set_continuous_model(a_c, b_c, interval, stage=None): discretises x' = A_c x + B_c u by
    /// zero-order hold over `interval` seconds (eqs 2.63-2.65) and sets it for every stage (or
    /// stage `stage`).
    #[pyo3(signature = (a_c, b_c, interval, stage=None))]
    fn set_continuous_model(
        &mut self,
        a_c: &Bound<'_, PyAny>,
        b_c: &Bound<'_, PyAny>,
        interval: f64,
        stage: Option<usize>,
    ) -> PyResult<()> {
        let (n, m) = (self.n(), self.m());
        let a = matrix("a_c", a_c, n, n)?;
        let b = matrix("b_c", b_c, n, m)?;
        let interval = number("interval", interval)?;
        match stage {
            None => self.mpc.set_continuous_model(&a, &b, interval),
            Some(k) => self.mpc.set_stage_continuous_model(k, &a, &b, interval),
        }
        .map_err(rust_error)
    }

    /// set_reference(reference, stage=None): the state reference. Shape (n,): the same for every
    /// stage (or for stage `stage` in 1..=N); shape (N, n): r_1 .. r_N.
    #[pyo3(signature = (reference, stage=None))]
    fn set_reference(
        &mut self,
        reference: &Bound<'_, PyAny>,
        stage: Option<usize>,
    ) -> PyResult<()> {
        self.reference(reference, stage)
    }

    /// set_input_reference(reference, stage=None): the input reference v_k the R term pulls
    /// toward (zero until set). Shape (m,) for every stage (or stage `stage` in 0..N), or (N, m).
    #[pyo3(signature = (reference, stage=None))]
    fn set_input_reference(
        &mut self,
        reference: &Bound<'_, PyAny>,
        stage: Option<usize>,
    ) -> PyResult<()> {
        self.input_reference(reference, stage)
    }

    /// update(*, a=None, b=None, reference=None, input_reference=None, max_iterations=None,
    /// time_limit=None): changes what is given in place, as OSQP's `update` (a and b together,
    /// for every stage; references as set_reference / set_input_reference). Everything else is
    /// kept, the warm start too.
    #[pyo3(signature = (*, a=None, b=None, reference=None, input_reference=None, max_iterations=None, time_limit=None))]
    fn update(
        &mut self,
        a: Option<&Bound<'_, PyAny>>,
        b: Option<&Bound<'_, PyAny>>,
        reference: Option<&Bound<'_, PyAny>>,
        input_reference: Option<&Bound<'_, PyAny>>,
        max_iterations: Option<u32>,
        time_limit: Option<f64>,
    ) -> PyResult<()> {
        match (a, b) {
            (Some(a), Some(b)) => self.model(a, b, None)?,
            (None, None) => {}
            _ => return Err(PyValueError::new_err("a, b: give both or neither")),
        }
        if let Some(r) = reference {
            self.reference(r, None)?;
        }
        if let Some(v) = input_reference {
            self.input_reference(v, None)?;
        }
        if let Some(iterations) = max_iterations {
            self.mpc
                .set_max_iterations(iterations)
                .map_err(rust_error)?;
        }
        if let Some(t) = time_limit {
            self.mpc
                .set_time_limit(Some(number("time_limit", t)?))
                .map_err(rust_error)?;
        }
        Ok(())
    }

    /// set_time_limit(seconds): the wall-clock limit per solve (None: no limit).
    fn set_time_limit(&mut self, seconds: Option<f64>) -> PyResult<()> {
        self.mpc.set_time_limit(seconds).map_err(rust_error)
    }

    /// set_max_iterations(n): the iteration limit per solve.
    fn set_max_iterations(&mut self, iterations: u32) -> PyResult<()> {
        self.mpc.set_max_iterations(iterations).map_err(rust_error)
    }

    /// Forgets the warm start and the last plan: the next solve starts cold.
    fn forget_previous_solution(&mut self) {
        self.mpc.forget_previous_solution();
    }

    /// solve(x0, u_prev) -> MpcResult: one step from the measured state x0 (n,) and the last
    /// applied input u_prev (m,). Never raises for a solver failure: the result's `u` is then the
    /// fallback (finite and admissible), `status` says why and `error` has the message.
    /// Raises ValueError for x0 or u_prev of the wrong shape or with NaN.
    fn solve<'py>(
        &mut self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u_prev: &Bound<'py, PyAny>,
    ) -> PyResult<PyMpcResult> {
        let (x0, u_prev) = self.step_data(x0, u_prev)?;
        let info = self.mpc.solve_into(&x0, &u_prev, &mut self.u);
        let solved = info.is_solved();
        let (n, m, horizon) = (self.n(), self.m(), self.horizon());
        let plan = |values: &[f64], width: usize| -> PyResult<Option<Py<PyArray2<f64>>>> {
            if solved {
                Ok(Some(mat(py, horizon, width, values.to_vec())?.unbind()))
            } else {
                Ok(None)
            }
        };
        let solution = self.mpc.last_solution();
        let iterations = match &info.error {
            Some(MpcError::SolverFailed { iterations, .. }) => *iterations,
            _ => info.iterations,
        };
        Ok(PyMpcResult {
            u: vec1(py, self.u.clone()).unbind(),
            status: status_name(info.status).to_owned(),
            solved,
            iterations,
            solve_time: info.solve_time.as_secs_f64(),
            max_slack: info.max_slack,
            cost: if solved { solution.cost() } else { f64::NAN },
            inputs: plan(solution.inputs(), m)?,
            states: plan(solution.states(), n)?,
            state_slack: if solved {
                let slack: Vec<f64> = (1..=horizon)
                    .flat_map(|k| solution.state_slack(k).to_vec())
                    .collect();
                Some(mat(py, horizon, n, slack)?.unbind())
            } else {
                None
            },
            error: info.error.map(|e| e.to_string()),
        })
    }

    /// export_qp(x0, u_prev) -> dict: the QP the next solve would solve, condensed and dense
    /// (states eliminated, the total limit as sign rows, scaled): min 1/2 z'Pz + q'z s.t.
    /// G z <= h. Keys P, q, G, h, variable_scale (z times it is in your units: inputs u_0 ..
    /// u_{N-1}, then the state slacks), cost_scale.
    fn export_qp<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u_prev: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (x0, u_prev) = self.step_data(x0, u_prev)?;
        let qp = self.mpc.export_qp(&x0, &u_prev).map_err(rust_error)?;
        let d = PyDict::new(py);
        d.set_item("P", dmatrix(py, &qp.hessian)?)?;
        d.set_item("q", vec1(py, qp.gradient.as_slice().to_vec()))?;
        d.set_item("G", dmatrix(py, &qp.constraints)?)?;
        d.set_item("h", vec1(py, qp.upper.as_slice().to_vec()))?;
        d.set_item(
            "variable_scale",
            vec1(py, qp.variable_scale.as_slice().to_vec()),
        )?;
        d.set_item("cost_scale", qp.cost_scale)?;
        Ok(d)
    }

    /// reference_solution(x0, u_prev) -> dict: the exact optimum of export_qp's QP by mpc-core's
    /// reference active-set method, with its KKT certificate. Keys z, multipliers, u (the
    /// inputs in your units, (N, m)), kkt_worst (largest residual, scaled units).
    fn reference_solution<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u_prev: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (x0, u_prev) = self.step_data(x0, u_prev)?;
        let qp = self.mpc.export_qp(&x0, &u_prev).map_err(rust_error)?;
        let exact = qp.certified_solution().map_err(rust_error)?;
        let (m, horizon) = (self.m(), self.horizon());
        let inputs: Vec<f64> = (0..m * horizon)
            .map(|i| exact.z[i] * qp.variable_scale[i])
            .collect();
        let d = PyDict::new(py);
        d.set_item("z", vec1(py, exact.z.as_slice().to_vec()))?;
        d.set_item(
            "multipliers",
            vec1(py, exact.multipliers.as_slice().to_vec()),
        )?;
        d.set_item("u", mat(py, horizon, m, inputs)?)?;
        d.set_item("kkt_worst", exact.certificate.worst())?;
        Ok(d)
    }

    /// fallback_input(u_prev) -> array: the input a failing step would return now.
    fn fallback_input<'py>(
        &mut self,
        py: Python<'py>,
        u_prev: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let u_prev = vector("u_prev", u_prev, self.m())?;
        Ok(vec1(py, self.mpc.fallback_input(&u_prev).to_vec()))
    }

    /// is_admissible_input(u) -> bool: whether u is inside the input box and the total limit.
    fn is_admissible_input(&self, u: &Bound<'_, PyAny>) -> PyResult<bool> {
        let u = shaped("u", u, &[self.m()])?;
        Ok(self.mpc.is_admissible_input(&u))
    }

    fn __repr__(&self) -> String {
        format!(
            "Mpc(n={}, m={}, horizon={}, backend={:?})",
            self.n(),
            self.m(),
            self.horizon(),
            self.mpc.backend()
        )
    }
}

/// What one Mpc.solve did.
///
/// u: the input to apply (m,): the solution's first input, or the fallback when the step
/// failed; always finite and admissible. status: 'solved', 'reduced_accuracy',
/// 'iteration_limit', 'time_limit', 'infeasible', 'numerical_error' or 'invalid_data'.
/// solved: whether u is a solution (not the fallback). iterations, solve_time (s), cost,
/// max_slack (largest state-limit slack, the state's units). inputs (N, m), states (N, n:
/// x_1 .. x_N) and state_slack (N, n): the plan (None when the step failed). error: the
/// failure's message, or None.
#[pyclass(name = "MpcResult", module = "hydraulic_arm_control", get_all, frozen)]
pub struct PyMpcResult {
    u: Py<PyArray1<f64>>,
    status: String,
    solved: bool,
    iterations: u32,
    solve_time: f64,
    cost: f64,
    max_slack: f64,
    inputs: Option<Py<PyArray2<f64>>>,
    states: Option<Py<PyArray2<f64>>>,
    state_slack: Option<Py<PyArray2<f64>>>,
    error: Option<String>,
}

#[pymethods]
impl PyMpcResult {
    fn __repr__(&self) -> String {
        format!(
            "MpcResult(status='{}', iterations={}, solve_time={:.3e})",
            self.status, self.iterations, self.solve_time
        )
    }
}
