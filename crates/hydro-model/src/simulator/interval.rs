//! One control interval's integration: the state each method keeps between intervals
//! ([`SolverState`], [`fresh_state`]) and the stepping to the interval's end with the samples
//! and steps handed to an observer ([`run_interval`]: diffsol's methods in `drive`, the crate's
//! ROS34PW2 in `drive_rosenbrock`).

use diffsol::{
    BdfState, NonLinearOp, OdeEquations, OdeSolverMethod, OdeSolverProblem, OdeSolverState,
    OdeSolverStopReason, RkState, Vector, VectorCommon,
};

use super::{
    IntegrationMethod, Lu, Observation, ObservationKind, PlantEquations, SimulatorStatistics,
    Vec64, integration_error,
};
use crate::error::Result;
use crate::rosenbrock::{self, Ros34Pw2};

/// Where an interval starts and ends, and whether (with which first step) the method restarts.
pub(super) struct IntervalSetup {
    pub(super) t_end: f64,
    pub(super) restart: bool,
    pub(super) restart_step: f64,
    pub(super) start: f64,
}

/// The state a method keeps between intervals.
pub(super) enum SolverState {
    Bdf(BdfState<Vec64>),
    TrBdf2(RkState<Vec64>),
    Esdirk34(RkState<Vec64>),
    Ros34Pw2(Box<Ros34Pw2>),
}

/// A solver state for `method` at time `t` from the equations' `initial` vector.
pub(super) fn fresh_state(
    problem: &OdeSolverProblem<PlantEquations>,
    method: IntegrationMethod,
    t: f64,
    h: f64,
) -> Result<SolverState> {
    fn build<S: OdeSolverState<Vec64>>(
        problem: &OdeSolverProblem<PlantEquations>,
        t: f64,
        h: f64,
    ) -> Result<S> {
        let mut state = S::new_without_initialise(problem).map_err(|e| integration_error(t, e))?;
        let s = state.as_mut();
        *s.t = t;
        *s.h = h;
        Ok(state)
    }
    Ok(match method {
        IntegrationMethod::Bdf => SolverState::Bdf(build(problem, t, h)?),
        IntegrationMethod::TrBdf2 => SolverState::TrBdf2(build(problem, t, h)?),
        IntegrationMethod::Esdirk34 => SolverState::Esdirk34(build(problem, t, h)?),
        IntegrationMethod::Ros34Pw2 => SolverState::Ros34Pw2(Box::new(Ros34Pw2::new(
            &problem.eqn.initial,
            h,
            problem.rtol,
            problem.atol.inner().as_slice(),
        ))),
    })
}

/// An optional observer with its sample interval [s].
pub(super) type SampledObserver<'f> = Option<(f64, &'f mut dyn FnMut(Observation<'_>))>;

/// Buffers and counters an interval writes into.
pub(super) struct IntervalIo<'o, 'f> {
    pub(super) scales: &'o [f64],
    pub(super) si_state: &'o mut [f64],
    pub(super) interpolated: &'o mut Vec64,
    pub(super) interpolated_si: &'o mut [f64],
    pub(super) observer: &'o mut SampledObserver<'f>,
    pub(super) statistics: &'o mut SimulatorStatistics,
}

type IntervalResult<T> = std::result::Result<T, (f64, String)>;

/// Integrates one interval with the method of `state`; on failure returns time and message.
pub(super) fn run_interval(
    problem: &OdeSolverProblem<PlantEquations>,
    state: SolverState,
    setup: IntervalSetup,
    io: IntervalIo<'_, '_>,
) -> IntervalResult<SolverState> {
    let fail = |e: diffsol::DiffsolError| (setup.start, e.to_string());
    Ok(match state {
        SolverState::Bdf(s) => SolverState::Bdf(drive(
            problem.bdf_solver::<Lu>(s).map_err(fail)?,
            problem,
            &setup,
            io,
        )?),
        SolverState::TrBdf2(s) => SolverState::TrBdf2(drive(
            problem.tr_bdf2_solver::<Lu>(s).map_err(fail)?,
            problem,
            &setup,
            io,
        )?),
        SolverState::Esdirk34(s) => SolverState::Esdirk34(drive(
            problem.esdirk34_solver::<Lu>(s).map_err(fail)?,
            problem,
            &setup,
            io,
        )?),
        SolverState::Ros34Pw2(mut s) => {
            drive_rosenbrock(&mut s, problem, &setup, io)?;
            SolverState::Ros34Pw2(s)
        }
    })
}

/// [`drive`] for the crate's own [`Ros34Pw2`]: steps to the end of the interval, restarting
/// first if asked, and feeds the observer (samples from the Hermite interpolant).
fn drive_rosenbrock(
    solver: &mut Ros34Pw2,
    problem: &OdeSolverProblem<PlantEquations>,
    setup: &IntervalSetup,
    io: IntervalIo<'_, '_>,
) -> IntervalResult<()> {
    if setup.restart {
        solver.restart(setup.restart_step.min(setup.t_end - setup.start));
    }
    let mut counters = rosenbrock::Counters::default();
    let mut next_sample = io
        .observer
        .as_ref()
        .map(|(dt, _)| ((setup.start / dt + 1e-9).floor() + 1.0, *dt));
    let scales = io.scales;
    let interpolated = io.interpolated.inner_mut().as_mut_slice();
    let interpolated_si = &mut *io.interpolated_si;
    let si_state = &mut *io.si_state;
    let observer = &mut *io.observer;
    let result = solver.integrate(
        &problem.eqn,
        setup.start,
        setup.t_end,
        problem.ode_options.max_number_timesteps,
        &mut counters,
        |step| {
            let (Some((k, dt)), Some((_, obs))) = (next_sample.as_mut(), observer.as_mut()) else {
                return;
            };
            loop {
                let t_sample = *k * *dt;
                if t_sample > step.t1 + 1e-9 * *dt {
                    break;
                }
                rosenbrock::hermite(step, t_sample.min(step.t1), interpolated);
                for ((x, y), s) in interpolated_si.iter_mut().zip(&*interpolated).zip(scales) {
                    *x = y * s;
                }
                obs(Observation {
                    time: t_sample,
                    state: interpolated_si,
                    kind: ObservationKind::Sample,
                });
                *k += 1.0;
            }
            for ((x, y), s) in si_state.iter_mut().zip(step.y1).zip(scales) {
                *x = y * s;
            }
            obs(Observation {
                time: step.t1,
                state: si_state,
                kind: ObservationKind::Step,
            });
        },
    );
    io.statistics.steps += counters.steps;
    io.statistics.linear_solver_setups += counters.factorisations;
    io.statistics.error_test_failures += counters.rejected;
    for ((x, y), s) in io.si_state.iter_mut().zip(solver.state()).zip(scales) {
        *x = y * s;
    }
    result?;
    if let Some(i) = io.si_state.iter().position(|v| !v.is_finite()) {
        return Err((setup.t_end, format!("state entry {i} became non-finite")));
    }
    Ok(())
}

/// Steps `solver` to the end of the interval, restarting first if asked, and feeds the
/// observer.
fn drive<'a, S: OdeSolverMethod<'a, PlantEquations>>(
    mut solver: S,
    problem: &'a OdeSolverProblem<PlantEquations>,
    setup: &IntervalSetup,
    io: IntervalIo<'_, '_>,
) -> IntervalResult<S::State> {
    let fail = |t: f64, e: &dyn std::fmt::Display| (t, e.to_string());
    if setup.restart {
        let rhs = problem.eqn.rhs();
        let s = solver.state_mut();
        rhs.call_inplace(s.y, *s.t, s.dy);
        *s.h = setup.restart_step.min(setup.t_end - setup.start);
    }
    solver
        .set_stop_time(setup.t_end)
        .map_err(|e| fail(setup.start, &e))?;
    let mut next_sample = io
        .observer
        .as_ref()
        .map(|(dt, _)| ((setup.start / dt + 1e-9).floor() + 1.0, *dt));
    loop {
        let reason = solver.step().map_err(|e| fail(solver.state().t, &e))?;
        io.statistics.steps += 1;
        // to SI (into the caller's buffer), reject non-finite states
        let t_now = {
            let s = solver.state();
            for ((x, y), scale) in io
                .si_state
                .iter_mut()
                .zip(s.y.inner().as_slice())
                .zip(io.scales)
            {
                *x = y * scale;
            }
            s.t
        };
        if let Some(i) = io.si_state.iter().position(|v| !v.is_finite()) {
            return Err((t_now, format!("state entry {i} became non-finite")));
        }
        if let (Some((k, dt)), Some((_, obs))) = (next_sample.as_mut(), io.observer.as_mut()) {
            loop {
                let t_sample = *k * *dt;
                if t_sample > t_now + 1e-9 * *dt {
                    break;
                }
                let t_query = t_sample.min(t_now);
                solver
                    .interpolate_inplace(t_query, io.interpolated)
                    .map_err(|e| fail(t_query, &e))?;
                for ((x, y), s) in io
                    .interpolated_si
                    .iter_mut()
                    .zip(io.interpolated.inner().as_slice())
                    .zip(io.scales)
                {
                    *x = y * s;
                }
                obs(Observation {
                    time: t_sample,
                    state: io.interpolated_si,
                    kind: ObservationKind::Sample,
                });
                *k += 1.0;
            }
            obs(Observation {
                time: t_now,
                state: io.si_state,
                kind: ObservationKind::Step,
            });
        }
        if let OdeSolverStopReason::TstopReached = reason {
            break;
        }
    }
    let st = solver.get_statistics();
    io.statistics.newton_iterations += st.number_of_nonlinear_solver_iterations;
    io.statistics.linear_solver_setups += st.number_of_linear_solver_setups;
    io.statistics.error_test_failures += st.number_of_error_test_failures;
    io.statistics.newton_failures += st.number_of_nonlinear_solver_fails;
    Ok(solver.into_state())
}
