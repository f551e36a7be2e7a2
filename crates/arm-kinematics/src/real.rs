//! A minimal scalar abstraction so that the linkage maps can be evaluated both on plain `f64` and on
//! forward-mode dual numbers.
//!
//! The dual numbers give the exact time derivative of the cylinder-joint Jacobian xi (needed by the
//! cylinder-space Coriolis term of eq 3.55): evaluating the analytic xi of eqs 3.37, 3.41 and 3.47 at
//! `L + eps * Ldot` (with `eps^2 = 0`) yields `xi + eps * d(xi)/dt` with no truncation error.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// The operations the linkage formulas need. Implemented for `f64` and [`Dual`].
pub(crate) trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
{
    /// A constant (zero derivative).
    fn constant(value: f64) -> Self;
    /// The real (value) part.
    fn re(self) -> f64;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Arc cosine.
    fn acos(self) -> Self;
    /// Four-quadrant arc tangent of `self / x`.
    fn atan2(self, x: Self) -> Self;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
}

impl Real for f64 {
    #[inline]
    fn constant(value: f64) -> Self {
        value
    }
    #[inline]
    fn re(self) -> f64 {
        self
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn acos(self) -> Self {
        f64::acos(self)
    }
    #[inline]
    fn atan2(self, x: Self) -> Self {
        f64::atan2(self, x)
    }
    #[inline]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        f64::cos(self)
    }
}

/// A forward-mode dual number `re + du * eps` with `eps^2 = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Dual {
    /// Value.
    pub re: f64,
    /// Derivative (along the seeded direction).
    pub du: f64,
}

impl Dual {
    /// A variable with value `re` and derivative `du`.
    pub(crate) const fn new(re: f64, du: f64) -> Self {
        Self { re, du }
    }
}

impl Add for Dual {
    type Output = Self;
    #[inline]
    fn add(self, rhs: Self) -> Self {
        Self::new(self.re + rhs.re, self.du + rhs.du)
    }
}
impl Sub for Dual {
    type Output = Self;
    #[inline]
    fn sub(self, rhs: Self) -> Self {
        Self::new(self.re - rhs.re, self.du - rhs.du)
    }
}
impl Mul for Dual {
    type Output = Self;
    #[inline]
    fn mul(self, rhs: Self) -> Self {
        Self::new(self.re * rhs.re, self.du * rhs.re + self.re * rhs.du)
    }
}
impl Div for Dual {
    type Output = Self;
    #[inline]
    fn div(self, rhs: Self) -> Self {
        let value = self.re / rhs.re;
        Self::new(value, (self.du - value * rhs.du) / rhs.re)
    }
}
impl Neg for Dual {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Self::new(-self.re, -self.du)
    }
}
impl Add<f64> for Dual {
    type Output = Self;
    #[inline]
    fn add(self, rhs: f64) -> Self {
        Self::new(self.re + rhs, self.du)
    }
}
impl Sub<f64> for Dual {
    type Output = Self;
    #[inline]
    fn sub(self, rhs: f64) -> Self {
        Self::new(self.re - rhs, self.du)
    }
}
impl Mul<f64> for Dual {
    type Output = Self;
    #[inline]
    fn mul(self, rhs: f64) -> Self {
        Self::new(self.re * rhs, self.du * rhs)
    }
}
impl Div<f64> for Dual {
    type Output = Self;
    #[inline]
    fn div(self, rhs: f64) -> Self {
        Self::new(self.re / rhs, self.du / rhs)
    }
}

impl Real for Dual {
    #[inline]
    fn constant(value: f64) -> Self {
        Self::new(value, 0.0)
    }
    #[inline]
    fn re(self) -> f64 {
        self.re
    }
    #[inline]
    fn sqrt(self) -> Self {
        let root = self.re.sqrt();
        Self::new(root, self.du / (2.0 * root))
    }
    #[inline]
    fn acos(self) -> Self {
        Self::new(self.re.acos(), -self.du / (1.0 - self.re * self.re).sqrt())
    }
    #[inline]
    fn atan2(self, x: Self) -> Self {
        let denominator = x.re * x.re + self.re * self.re;
        Self::new(
            self.re.atan2(x.re),
            (x.re * self.du - self.re * x.du) / denominator,
        )
    }
    #[inline]
    fn sin(self) -> Self {
        Self::new(self.re.sin(), self.du * self.re.cos())
    }
    #[inline]
    fn cos(self) -> Self {
        Self::new(self.re.cos(), -self.du * self.re.sin())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central difference of a scalar function.
    fn central(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-6;
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn dual_derivatives_match_finite_differences() {
        let x = 0.37;
        let seed = Dual::new(x, 1.0);
        let checks: [(Dual, f64); 6] = [
            (seed.sqrt(), central(f64::sqrt, x)),
            (seed.acos(), central(f64::acos, x)),
            (seed.sin(), central(f64::sin, x)),
            (seed.cos(), central(f64::cos, x)),
            (
                seed.atan2(Dual::constant(-0.8) + seed * seed),
                central(|t| t.atan2(-0.8 + t * t), x),
            ),
            (
                (seed * seed - 2.0) / (seed + 3.0) * 1.5 - seed / 2.0,
                central(|t| (t * t - 2.0) / (t + 3.0) * 1.5 - t / 2.0, x),
            ),
        ];
        for (i, (dual, fd)) in checks.iter().enumerate() {
            assert!(
                (dual.du - fd).abs() < 1e-8,
                "check {i}: dual {} vs fd {fd}",
                dual.du
            );
        }
    }
}
