//! Unit tests of ROS34PW2: its transformed tables and order conditions, a linear system against
//! its matrix exponential, third-order convergence, the Hermite dense output, and the LU
//! factorisations (the arrowhead against the dense one, when the layout is taken, pivoting).

use super::*;

/// alpha_ij (strictly lower triangular, row by row: 21, 31, 32, 41, 42, 43).
const ALPHA: [f64; 6] = [
    8.717_330_430_169_18e-1,
    8.445_706_001_536_942e-1,
    -1.129_906_423_648_419e-1,
    0.0,
    0.0,
    1.0,
];
/// gamma_ij below the diagonal (row by row: 21, 31, 32, 41, 42, 43).
const GAMMA_LOWER: [f64; 6] = [
    -8.717_330_430_169_18e-1,
    -9.033_805_701_304_408e-1,
    5.418_067_238_809_533e-2,
    2.421_238_070_609_535e-1,
    -1.223_250_583_904_515,
    5.452_602_553_351_021e-1,
];
/// b_i, the order-3 weights (stiffly accurate: b_i = alpha_4i + gamma_4i).
const B: [f64; 4] = [
    2.421_238_070_609_535e-1,
    -1.223_250_583_904_515,
    1.545_260_255_335_102,
    4.358_665_215_084_59e-1,
];
/// b_hat_i, the embedded order-2 weights.
const B_HAT: [f64; 4] = [
    3.781_090_314_581_937e-1,
    -9.604_229_221_242_318e-2,
    5.0e-1,
    2.179_332_607_542_295e-1,
];

/// The transformed tables are `alpha Gamma^-1`, `diag(1 / gamma) - Gamma^-1` (times gamma),
/// `b Gamma^-1` and `(b - b_hat) Gamma^-1` of Rang and Angermann's table: multiplied back by
/// `Gamma` they give it again.
#[test]
fn transformed_tables_are_those_of_the_method() {
    let lower = |t: &[f64; 6], i: usize, j: usize| t[i * (i - 1) / 2 + j];
    // Gamma with gamma on its diagonal
    let gamma = |i: usize, j: usize| match i.cmp(&j) {
        std::cmp::Ordering::Equal => GAMMA,
        std::cmp::Ordering::Greater => lower(&GAMMA_LOWER, i, j),
        std::cmp::Ordering::Less => 0.0,
    };
    // Gamma^-1 = diag(1 / gamma) - c
    let inverse = |i: usize, j: usize| match i.cmp(&j) {
        std::cmp::Ordering::Equal => 1.0 / GAMMA,
        std::cmp::Ordering::Greater => -lower(&STAGE_C, i, j) / GAMMA,
        std::cmp::Ordering::Less => 0.0,
    };
    for i in 0..4 {
        for j in 0..4 {
            let identity: f64 = (0..4).map(|k| inverse(i, k) * gamma(k, j)).sum();
            let expected = if i == j { 1.0 } else { 0.0 };
            assert!(
                (identity - expected).abs() < 1e-14,
                "Gamma^-1 Gamma ({i}, {j})"
            );
        }
    }
    // a Gamma = alpha
    for i in 1..4 {
        for j in 0..i {
            let back: f64 = (j..i).map(|k| lower(&STAGE_A, i, k) * gamma(k, j)).sum();
            assert!(
                (back - lower(&ALPHA, i, j)).abs() < 1e-14,
                "alpha ({i}, {j})"
            );
        }
    }
    // m Gamma = b and (m - m_hat) Gamma = b - b_hat
    for j in 0..4 {
        let b: f64 = (j..4).map(|k| SOLUTION_M[k] * gamma(k, j)).sum();
        assert!((b - B[j]).abs() < 1e-14, "b {j}");
        let e: f64 = (j..4).map(|k| ERROR_M[k] * gamma(k, j)).sum();
        assert!((e - (B[j] - B_HAT[j])).abs() < 1e-14, "b - b_hat {j}");
    }
}

/// y' = A y with a stiff, lightly damped oscillator and a slow mode.
struct Linear {
    a: [f64; 9],
}

impl Equations for Linear {
    fn rhs(&self, y: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = (0..3).map(|c| self.a[c * 3 + i] * y[c]).sum();
        }
    }
    fn jacobian(&self, _y: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.a);
    }
}

#[test]
fn coefficients_meet_the_order_conditions() {
    // order 3 of y_1 (Hairer-Wanner IV.7 table 7.1, with beta_ij = alpha_ij + gamma_ij)
    let alpha = |i: usize, j: usize| {
        if j < i {
            ALPHA[i * (i - 1) / 2 + j]
        } else {
            0.0
        }
    };
    let beta = |i: usize, j: usize| {
        if j < i {
            ALPHA[i * (i - 1) / 2 + j] + GAMMA_LOWER[i * (i - 1) / 2 + j]
        } else if i == j {
            GAMMA
        } else {
            0.0
        }
    };
    let row = |f: &dyn Fn(usize, usize) -> f64, i: usize| (0..4).map(|j| f(i, j)).sum::<f64>();
    let sum_b: f64 = B.iter().sum();
    assert!((sum_b - 1.0).abs() < 1e-14);
    let beta_prime = |i: usize| row(&beta, i) - GAMMA;
    let o2: f64 = (0..4).map(|i| B[i] * beta_prime(i)).sum();
    assert!((o2 - (0.5 - GAMMA)).abs() < 1e-14, "{o2}");
    let o3a: f64 = (0..4).map(|i| B[i] * row(&alpha, i).powi(2)).sum();
    assert!((o3a - 1.0 / 3.0).abs() < 1e-14, "{o3a}");
    let o3b: f64 = (0..4)
        .map(|i| B[i] * (0..4).map(|k| beta(i, k) * beta_prime(k)).sum::<f64>())
        .sum::<f64>()
        - GAMMA * (0.5 - GAMMA);
    assert!(
        (o3b - (1.0 / 6.0 - GAMMA + GAMMA * GAMMA)).abs() < 1e-14,
        "{o3b}"
    );
    // the embedded solution: order 2
    let e1: f64 = B_HAT.iter().sum();
    assert!((e1 - 1.0).abs() < 1e-14);
    let e2: f64 = (0..4).map(|i| B_HAT[i] * beta_prime(i)).sum();
    assert!((e2 - (0.5 - GAMMA)).abs() < 1e-14, "{e2}");
    // stiffly accurate
    for (j, b) in B.iter().enumerate() {
        assert!((beta(3, j) - b).abs() < 1e-14);
    }
}

#[test]
fn linear_system_matches_its_matrix_exponential() {
    // x1'' + 2 zeta w x1' + w^2 x1 = 0 (w = 2 pi 300 Hz, zeta = 1e-3), x3' = -x3 / 0.1
    let w = 2.0 * std::f64::consts::PI * 300.0;
    let zeta = 1e-3;
    let eqn = Linear {
        a: [0.0, -w * w, 0.0, 1.0, -2.0 * zeta * w, 0.0, 0.0, 0.0, -10.0],
    };
    let y0 = [1e-3, 0.0, 1.0];
    let mut integrator = Ros34Pw2::new(&y0, 1e-5, 1e-8, &[1e-12, 1e-9, 1e-12]);
    let mut counters = Counters::default();
    integrator
        .integrate(&eqn, 0.0, 0.05, 100_000, &mut counters, |_| {})
        .expect("integrates");
    let t: f64 = 0.05;
    let wd = w * (1.0 - zeta * zeta).sqrt();
    let x1 = 1e-3 * (-zeta * w * t).exp() * ((wd * t).cos() + zeta * w / wd * (wd * t).sin());
    let y = integrator.state();
    assert!((y[0] - x1).abs() < 1e-8, "{} vs {x1}", y[0]);
    assert!((y[2] - (-t / 0.1).exp()).abs() < 1e-8, "{}", y[2]);
    assert!(counters.steps > 10, "{counters:?}");
    // the factorised matrix is kept while the step size stays
    assert!(
        counters.factorisations < counters.steps + counters.rejected,
        "{counters:?}"
    );
}

#[test]
fn global_error_falls_with_the_third_power_of_the_step() {
    // a nonlinear two-state system with a faster second mode
    struct Nonlinear;
    impl Equations for Nonlinear {
        fn rhs(&self, y: &[f64], out: &mut [f64]) {
            out[0] = -y[0] * y[0] + y[1];
            out[1] = -5.0 * (y[1] - y[0].sin());
        }
        fn jacobian(&self, y: &[f64], out: &mut [f64]) {
            out.copy_from_slice(&[-2.0 * y[0], 5.0 * y[0].cos(), 1.0, -5.0]);
        }
    }
    // fixed steps: each interval one step of its whole length (tolerances never binding)
    let run = |steps: usize| {
        let dt = 1.0 / steps as f64;
        let mut integrator = Ros34Pw2::new(&[1.0, 0.0], dt, 1e30, &[1e30; 2]);
        let mut counters = Counters::default();
        for k in 0..steps {
            integrator.restart(dt);
            let t = k as f64 * dt;
            integrator
                .integrate(&Nonlinear, t, t + dt, 1, &mut counters, |_| {})
                .expect("integrates");
        }
        assert_eq!(counters.steps, steps);
        integrator.state()[0]
    };
    let reference = {
        let mut integrator = Ros34Pw2::new(&[1.0, 0.0], 1e-6, 1e-13, &[1e-15; 2]);
        let mut counters = Counters::default();
        integrator
            .integrate(&Nonlinear, 0.0, 1.0, 1_000_000, &mut counters, |_| {})
            .expect("integrates");
        integrator.state()[0]
    };
    let e1 = (run(40) - reference).abs();
    let e2 = (run(80) - reference).abs();
    let ratio = e1 / e2;
    assert!(ratio > 6.5 && ratio < 10.0, "{e1:e} {e2:e} ratio {ratio}");
}

#[test]
fn hermite_reproduces_a_cubic() {
    let p = |t: f64| 1.0 + 2.0 * t - t * t + 0.5 * t * t * t;
    let dp = |t: f64| 2.0 - 2.0 * t + 1.5 * t * t;
    let (t0, t1) = (0.2, 0.7);
    let view = StepView {
        t0,
        t1,
        y0: &[p(t0)],
        y1: &[p(t1)],
        f0: &[dp(t0)],
        f1: &[dp(t1)],
    };
    let mut out = [0.0];
    for t in [0.2, 0.3, 0.45, 0.69, 0.7] {
        hermite(&view, t, &mut out);
        assert!((out[0] - p(t)).abs() < 1e-14);
    }
}

/// A random arrowhead (column-major), `count` blocks of `size` and a border of `extra`,
/// from a small linear congruential generator.
fn arrowhead(size: usize, count: usize, extra: usize, seed: u64) -> (Vec<f64>, usize) {
    let n = size * count + extra;
    let mut state = seed;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mut a = vec![0.0; n * n];
    let layout = Layout::Arrow { size, count };
    for col in 0..n {
        let ((start, end), border) = column_rows(layout, n, col);
        for row in (start..end).chain(border..n) {
            a[col * n + row] = next();
        }
    }
    (a, n)
}

fn dense_solution(a: &[f64], n: usize, b: &[f64]) -> Vec<f64> {
    let (mut lu, mut piv, mut x) = (a.to_vec(), vec![0; n], b.to_vec());
    assert!(lu_factor(&mut lu, &mut piv, n));
    lu_solve(&lu, &piv, n, &mut x);
    x
}

#[test]
fn arrowhead_lu_solves_as_the_dense_lu_does() {
    let (mut fallbacks, mut fixed_checked, mut packed_solved) = (0, 0, 0);
    for seed in 0..400 {
        let (size, count, extra) = (
            1 + seed as usize % 6,
            1 + seed as usize % 5,
            seed as usize % 4,
        );
        let (a, n) = arrowhead(size, count, extra, seed);
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let b: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|c| a[c * n + i] * x[c]).sum())
            .collect();
        let (mut lu, mut piv) = (a.clone(), vec![0; n]);
        if !arrow_lu_factor(&mut lu, &mut piv, n, size, count) {
            fallbacks += 1;
            continue;
        }
        let mut arrow = b.clone();
        arrow_lu_solve(&lu, &piv, n, size, count, &mut arrow);
        if size == PLANT_BLOCK && n == size * count + PLANT_BORDER {
            // the plant's sizes: the packed form gives bit for bit the general loops'
            // iteration matrix, factors (or the same refusal) and solution
            fixed_checked += 1;
            let mut jac = PlantArrow::new(count);
            assert!(jac.pack(&a));
            let h = 0.05 + (seed % 7) as f64;
            let (mut general, mut general_piv) = (vec![0.0; n * n], vec![0; n]);
            iteration_matrix(&mut general, &a, h, n);
            let general_ok = arrow_lu_factor(&mut general, &mut general_piv, n, size, count);
            let mut packed = PlantArrow::new(count);
            packed.set_iteration_matrix(&jac, h, GAMMA);
            assert_eq!(packed.factor(PIVOT_THRESHOLD), general_ok, "seed {seed}");
            if general_ok {
                packed_solved += 1;
                let (mut by_general, mut by_packed) = (b.clone(), b.clone());
                arrow_lu_solve(&general, &general_piv, n, size, count, &mut by_general);
                packed.solve(&mut by_packed);
                for i in 0..n {
                    assert_eq!(
                        by_packed[i].to_bits(),
                        by_general[i].to_bits(),
                        "{seed} {i}"
                    );
                }
            }
        }
        // the factors are those of a dense LU with these interchanges: the dense solve
        // with them gives the same solution
        let mut through_dense = b.clone();
        lu_solve(&lu, &piv, n, &mut through_dense);
        let reference = dense_solution(&a, n, &b);
        let scale = reference.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
        for ((u, v), w) in arrow.iter().zip(&through_dense).zip(&x) {
            assert!((u - v).abs() <= 1e-12 * scale, "seed {seed}: {u} vs {v}");
            assert!((u - w).abs() <= 1e-9 * scale, "seed {seed}: {u} vs {w}");
        }
    }
    // random blocks are sometimes badly pivoted against their border rows
    assert!(fallbacks < 120, "{fallbacks} of 400 fell back");
    assert!(fixed_checked >= 15, "{fixed_checked}");
    assert!(packed_solved >= 10, "{packed_solved}");
}

#[test]
fn layout_is_taken_only_when_the_pattern_holds() {
    let (mut a, n) = arrowhead(5, 4, 2, 7);
    assert_eq!(
        layout_of(&a, n, Some((5, 4))),
        Layout::Arrow { size: 5, count: 4 }
    );
    assert_eq!(layout_of(&a, n, None), Layout::Dense);
    assert_eq!(layout_of(&a, n, Some((5, 5))), Layout::Dense);
    // a coupling between two blocks (a rigid load's mass matrix couples the velocities)
    a[6 * n + 1] = 1e-30;
    assert_eq!(layout_of(&a, n, Some((5, 4))), Layout::Dense);
}

/// `y' = A y` for a column-major `a`, with an optional block structure hint.
struct Hinted {
    a: Vec<f64>,
    n: usize,
    hint: Option<(usize, usize)>,
}

impl Equations for Hinted {
    fn rhs(&self, y: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            *o = (0..self.n).map(|c| self.a[c * self.n + i] * y[c]).sum();
        }
    }
    fn jacobian(&self, _y: &[f64], out: &mut [f64]) {
        out.copy_from_slice(&self.a);
    }
    fn blocks(&self) -> Option<(usize, usize)> {
        self.hint
    }
}

/// Integrates `eqn` over `steps` fixed steps of `dt` (tolerances never binding).
fn fixed_steps(eqn: &Hinted, dt: f64, steps: usize) -> (Vec<f64>, Counters) {
    let y0: Vec<f64> = (0..eqn.n).map(|i| 1.0 + 0.1 * i as f64).collect();
    let mut integrator = Ros34Pw2::new(&y0, dt, 1e30, &vec![1e30; eqn.n]);
    let mut counters = Counters::default();
    integrator
        .integrate(eqn, 0.0, dt * steps as f64, steps, &mut counters, |_| {})
        .expect("integrates");
    (integrator.state().to_vec(), counters)
}

#[test]
fn the_structured_integration_equals_the_dense_one() {
    // a stable arrowhead: 4 blocks of 5 and a border of 2, with a stiff diagonal
    let (mut a, n) = arrowhead(5, 4, 2, 11);
    for i in 0..n {
        a[i * n + i] -= 50.0 * (1.0 + i as f64);
    }
    let dense = Hinted {
        a: a.clone(),
        n,
        hint: None,
    };
    let arrow = Hinted {
        a,
        n,
        hint: Some((5, 4)),
    };
    let (y_dense, c_dense) = fixed_steps(&dense, 1e-2, 20);
    let (y_arrow, c_arrow) = fixed_steps(&arrow, 1e-2, 20);
    for (u, v) in y_arrow.iter().zip(&y_dense) {
        assert!((u - v).abs() <= 1e-12 * (1.0 + v.abs()), "{u} vs {v}");
    }
    assert_eq!(c_arrow.steps, c_dense.steps);
    assert_eq!(c_arrow.dense_fallbacks, 0, "{c_arrow:?}");
}

#[test]
fn a_zero_block_pivot_falls_back_to_the_dense_lu() {
    // two blocks of one state and a border of one. With a_00 = 1 / (gamma dt) the block
    // pivot 1 - dt gamma a_00 is zero, while the border row of that column is not: the
    // structured factorisation refuses, the dense one pivots on the border row.
    let dt = 1e-2;
    let n = 3;
    let a = vec![
        1.0 / (GAMMA * dt),
        0.0,
        -20.0, // column 0
        0.0,
        -3.0,
        5.0, // column 1
        -4.0,
        2.0,
        -30.0, // column 2
    ];
    let (mut lu, mut piv) = (
        a.iter().map(|v| -dt * GAMMA * v).collect::<Vec<_>>(),
        vec![0; n],
    );
    for i in 0..n {
        lu[i * n + i] += 1.0;
    }
    assert!(!arrow_lu_factor(&mut lu, &mut piv, n, 1, 2));
    let dense = Hinted {
        a: a.clone(),
        n,
        hint: None,
    };
    let arrow = Hinted {
        a,
        n,
        hint: Some((1, 2)),
    };
    let (y_dense, _) = fixed_steps(&dense, dt, 1);
    let (y_arrow, counters) = fixed_steps(&arrow, dt, 1);
    assert_eq!(counters.dense_fallbacks, 1, "{counters:?}");
    assert_eq!(y_arrow, y_dense);
}

#[test]
fn lu_solves_a_system_that_needs_pivoting() {
    let a = [0.0, 1.0, 2.0, 1.0, 1.0, 0.0, 3.0, -1.0, 1.0]; // column-major
    let x = [1.0, -2.0, 0.5];
    let mut b = [0.0; 3];
    for (i, bi) in b.iter_mut().enumerate() {
        *bi = (0..3).map(|c| a[c * 3 + i] * x[c]).sum();
    }
    let mut lu = a;
    let mut piv = [0; 3];
    assert!(lu_factor(&mut lu, &mut piv, 3));
    lu_solve(&lu, &piv, 3, &mut b);
    for (u, v) in b.iter().zip(&x) {
        assert!((u - v).abs() < 1e-14);
    }
    let mut singular = [1.0, 2.0, 2.0, 4.0];
    assert!(!lu_factor(&mut singular, &mut [0; 2], 2));
}
