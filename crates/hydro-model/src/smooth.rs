//! Smooth building blocks: the regularised orifice root, saturation gates, ramps.
//!
//! Each function returns `(value, derivative)` so that the right-hand side and the analytic
//! Jacobian are computed from the same expressions.

/// Regularised signed square root, the pressure part of the orifice equation with the sign
/// outside the root (eqs 3.7-3.8 as corrected in `docs/thesis-corrections.md`): `sign(dp) sqrt(|dp|)` for
/// `|dp| >= p_tr`, and below the transition pressure `p_tr` the odd cubic
/// `sqrt(p_tr) (5u - u^3) / 4` with `u = dp / p_tr`, which meets the root with equal value and
/// slope at `|u| = 1` and has the finite slope `5 / (4 sqrt(p_tr))` at `dp = 0` (the pure root's
/// slope is infinite there, which stalls Newton iterations).
pub fn signed_root(dp: f64, transition: f64, sqrt_transition: f64) -> (f64, f64) {
    let magnitude = dp.abs();
    if magnitude >= transition {
        let root = magnitude.sqrt();
        (dp.signum() * root, 0.5 / root)
    } else {
        let u = dp / transition;
        (
            sqrt_transition * (5.0 * u - u * u * u) * 0.25,
            (5.0 - 3.0 * u * u) * 0.25 / sqrt_transition,
        )
    }
}

/// One-way (check-valve) regularised root: zero for `dp <= 0`, `sqrt(dp)` for `dp >= p_tr`, and
/// between them `sqrt(p_tr) (5u^2 - 3u^3) / 2`, which is C1 at both ends. Used for the supply
/// orifice, which passes flow only from the pump into a chamber (the load-holding check valve
/// of a load-sensing valve section, and the `max(Q, 0)` of eq 3.15).
pub fn check_root(dp: f64, transition: f64, sqrt_transition: f64) -> (f64, f64) {
    if dp <= 0.0 {
        (0.0, 0.0)
    } else if dp >= transition {
        let root = dp.sqrt();
        (root, 0.5 / root)
    } else {
        let u = dp / transition;
        (
            sqrt_transition * (5.0 * u * u - 3.0 * u * u * u) * 0.5,
            (10.0 * u - 9.0 * u * u) * 0.5 / sqrt_transition,
        )
    }
}

/// Smoothstep `3s^2 - 2s^3` clamped to [0, 1] and its derivative in `s`.
pub fn smoothstep(s: f64) -> (f64, f64) {
    if s <= 0.0 {
        (0.0, 0.0)
    } else if s >= 1.0 {
        (1.0, 0.0)
    } else {
        (s * s * (3.0 - 2.0 * s), 6.0 * s * (1.0 - s))
    }
}

/// C1 ramp: 0 for `p <= 0`, `p^2 / (2d)` up to `d`, then `p - d/2`.
pub fn soft_ramp(p: f64, d: f64) -> (f64, f64) {
    if p <= 0.0 {
        (0.0, 0.0)
    } else if p < d {
        (0.5 * p * p / d, p / d)
    } else {
        (p - 0.5 * d, 1.0)
    }
}

/// C1 ramp that is exactly the identity beyond its transition: 0 for `p <= 0`,
/// `2p^2/d - p^3/d^2` on `[0, d]` (value `d` and slope 1 at `p = d`, slope 0 at 0, monotone),
/// `p` beyond. The opening of a port valve past its cracking pressure
/// ([`crate::params::PortValveCharacteristic`]): its flow is then exactly linear in the
/// pressure once the valve is open by more than `d`.
pub fn port_ramp(p: f64, d: f64) -> (f64, f64) {
    if p <= 0.0 {
        (0.0, 0.0)
    } else if p < d {
        let u = p / d;
        (p * u * (2.0 - u), u * (4.0 - 3.0 * u))
    } else {
        (p, 1.0)
    }
}

/// Saturation gate over a band: 0 at or beyond the limit (`distance <= 0`), rising linearly to 1
/// at `distance = band`. Multiplying an outward rate by it makes the state approach its limit
/// exponentially instead of crossing it (the hybrid "rate = 0 at the limit" of eqs 3.16-3.17
/// without an event).
pub fn gate(distance: f64, band: f64) -> (f64, f64) {
    if distance <= 0.0 {
        (0.0, 0.0)
    } else if distance >= band {
        (1.0, 0.0)
    } else {
        (distance / band, 1.0 / band)
    }
}

/// `tanh(x)` for the friction law (eq 3.2's `tanh(k_tanh v)`), evaluated through `exp` where
/// glibc's `tanh` goes through the slower `expm1`: for `|x| >= 5` as `1 - 2 / (e^(2|x|) + 1)`,
/// glibc's own formula (`1 - 2 / (expm1(2|x|) + 2)`) with `exp` in place of `expm1`; `+-1` for
/// `|x| >= 19.5`, where `tanh` rounds to it; `f64::tanh` below 5. The two formulas differ
/// there by a few units in the last place of a term below 9.1e-5, which can move the result
/// (within 1e-4 of 1) by one ulp: in none of 300 000 random points of [5, 19.5] did it (from
/// 3 on, 8 did), but over the millions of calls of a robustness study it does now and then
/// (8 of its 1400 runs moved; docs/hydraulics.md). With k_tanh = 1e3 s/m, `|x| >= 5` is a piston faster than 5 mm/s, where the
/// friction has saturated: most calls of a moving arm.
pub fn friction_tanh(x: f64) -> f64 {
    let a = x.abs();
    if a >= 19.5 {
        1.0_f64.copysign(x)
    } else if a >= 5.0 {
        (1.0 - 2.0 / ((2.0 * a).exp() + 1.0)).copysign(x)
    } else {
        x.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn central(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn roots_are_exact_above_the_transition_and_c1_at_it() {
        let pt: f64 = 2.0e4;
        let s = pt.sqrt();
        for dp in [2.0e4, 5.0e4, 1.0e6, 2.5e7] {
            assert!((signed_root(dp, pt, s).0 - dp.sqrt()).abs() < 1e-12 * dp.sqrt());
            assert!((signed_root(-dp, pt, s).0 + dp.sqrt()).abs() < 1e-12 * dp.sqrt());
            assert!((check_root(dp, pt, s).0 - dp.sqrt()).abs() < 1e-12 * dp.sqrt());
        }
        // continuity of value and slope across the transition
        for f in [signed_root as fn(f64, f64, f64) -> (f64, f64), check_root] {
            let (a, da) = f(pt * (1.0 - 1e-9), pt, s);
            let (b, db) = f(pt * (1.0 + 1e-9), pt, s);
            assert!((a - b).abs() < 1e-6, "{a} {b}");
            assert!((da - db).abs() < 1e-8 * da.abs(), "{da} {db}");
        }
        assert_eq!(check_root(-1.0, pt, s), (0.0, 0.0));
        // the port ramp: C1 at 0 and d, exact beyond d, monotone
        let d = 1.0e5;
        assert_eq!(port_ramp(-1.0, d), (0.0, 0.0));
        assert_eq!(port_ramp(3.0e5, d), (3.0e5, 1.0));
        let (a, da) = port_ramp(d * (1.0 - 1e-12), d);
        assert!((a - d).abs() < 1e-6 && (da - 1.0).abs() < 1e-9, "{a} {da}");
        assert!(port_ramp(1e-9 * d, d).1 < 1e-8);
        let mut last = 0.0;
        for k in 1..=100 {
            let (v, dv) = port_ramp(k as f64 * 0.01 * d, d);
            assert!(v > last && dv > 0.0);
            last = v;
        }
        assert!((signed_root(0.0, pt, s).1 - 1.25 / s).abs() < 1e-15);
    }

    proptest! {
        #[test]
        fn derivatives_match_finite_differences(dp in -3.0e5f64..3.0e5, pt in 1.0e3f64..1.0e5) {
            let s = pt.sqrt();
            prop_assume!((dp.abs() - pt).abs() > 1e-3 * pt && dp.abs() > 1e-3 * pt);
            let h = 1e-6 * pt;
            let fd = central(|x| signed_root(x, pt, s).0, dp, h);
            prop_assert!((fd - signed_root(dp, pt, s).1).abs() <= 1e-5 * fd.abs().max(1e-6));
            let fd = central(|x| check_root(x, pt, s).0, dp, h);
            prop_assert!((fd - check_root(dp, pt, s).1).abs() <= 1e-5 * fd.abs().max(1e-6));
        }

        #[test]
        fn roots_are_monotone(a in -1.0e6f64..1.0e6, b in -1.0e6f64..1.0e6) {
            let (pt, s) = (2.0e4, 2.0e4f64.sqrt());
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            prop_assert!(signed_root(lo, pt, s).0 <= signed_root(hi, pt, s).0);
            prop_assert!(check_root(lo, pt, s).0 <= check_root(hi, pt, s).0);
            prop_assert!(signed_root(a, pt, s).1 > 0.0);
            prop_assert!(check_root(a, pt, s).1 >= 0.0);
        }

        #[test]
        fn smoothstep_ramp_gate_derivatives(x in -0.5f64..1.5) {
            prop_assume!(x.abs() > 1e-4 && (x - 1.0).abs() > 1e-4);
            let fd = central(|s| smoothstep(s).0, x, 1e-7);
            prop_assert!((fd - smoothstep(x).1).abs() < 1e-6);
            let fd = central(|p| soft_ramp(p, 1.0).0, x, 1e-7);
            prop_assert!((fd - soft_ramp(x, 1.0).1).abs() < 1e-6);
            let fd = central(|d| gate(d, 1.0).0, x, 1e-7);
            prop_assert!((fd - gate(x, 1.0).1).abs() < 1e-6);
            let fd = central(|p| port_ramp(p, 1.0).0, x, 1e-7);
            prop_assert!((fd - port_ramp(x, 1.0).1).abs() < 1e-6);
        }
    }

    #[test]
    fn friction_tanh_is_tanh_to_an_ulp() {
        // against libm's tanh on a fine grid through every branch, both signs, and the
        // special values
        let mut differ = 0;
        for i in 0..=400_000 {
            let x = i as f64 * 6.0e-5;
            for x in [x, -x] {
                let (fast, libm) = (friction_tanh(x), x.tanh());
                let ulps = (fast.to_bits() as i64 - libm.to_bits() as i64).abs();
                assert!(ulps <= 1, "x = {x}: {fast} vs {libm}");
                differ += usize::from(ulps == 1);
            }
        }
        assert!(differ < 100, "{differ} of 800002 differ by an ulp");
        assert_eq!(friction_tanh(f64::INFINITY), 1.0);
        assert_eq!(friction_tanh(f64::NEG_INFINITY), -1.0);
        assert!(friction_tanh(f64::NAN).is_nan());
        assert_eq!(friction_tanh(0.0), 0.0);
    }
}
