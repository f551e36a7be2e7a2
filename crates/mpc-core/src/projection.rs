//! Making any input admissible: inside the input box and within the total-input limit.

/// Projects inputs onto `{lower <= u <= upper, sum_i |u_i| <= limit}` (a convex set that the
/// configuration check guarantees is not empty).
#[derive(Debug, Clone)]
pub(crate) struct InputProjector {
    lower: Vec<f64>,
    upper: Vec<f64>,
    limit: Option<f64>,
    /// The box point closest to zero; it satisfies the total limit.
    anchor: Vec<f64>,
    anchor_total: f64,
}

impl InputProjector {
    pub(crate) fn new(lower: Vec<f64>, upper: Vec<f64>, limit: Option<f64>) -> Self {
        let anchor: Vec<f64> = lower
            .iter()
            .zip(&upper)
            .map(|(lower, upper)| 0.0f64.clamp(*lower, *upper))
            .collect();
        let anchor_total = anchor.iter().map(|value| value.abs()).sum();
        Self {
            lower,
            upper,
            limit,
            anchor,
            anchor_total,
        }
    }

    /// The admissible point closest to zero (the `Hold` fallback).
    pub(crate) fn hold(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.anchor);
    }

    /// Whether `u` is admissible.
    pub(crate) fn is_admissible(&self, u: &[f64]) -> bool {
        let in_box =
            u.iter()
                .zip(self.lower.iter().zip(&self.upper))
                .all(|(value, (lower, upper))| {
                    value.is_finite() && *lower <= *value && *value <= *upper
                });
        in_box
            && self
                .limit
                .is_none_or(|limit| u.iter().map(|value| value.abs()).sum::<f64>() <= limit)
    }

    /// Makes `u` admissible in place and returns the largest change of an entry.
    ///
    /// Non-finite entries are replaced by the anchor; the rest are clamped to the box; if the
    /// total is still above the limit, `u` is moved along the segment toward the anchor just far
    /// enough (by convexity of `sum |u_i|` the point found satisfies the limit). For an input
    /// that was admissible up to rounding, the change is of the order of that rounding.
    pub(crate) fn project(&self, u: &mut [f64]) -> f64 {
        let mut change: f64 = 0.0;
        for (i, entry) in u.iter_mut().enumerate() {
            let original = *entry;
            if original.is_finite() {
                *entry = original.clamp(self.lower[i], self.upper[i]);
                change = change.max((*entry - original).abs());
            } else {
                *entry = self.anchor[i];
                change = f64::INFINITY;
            }
        }
        if let Some(limit) = self.limit {
            let total: f64 = u.iter().map(|value| value.abs()).sum();
            if total > limit {
                // total > limit >= anchor_total, so the denominator is positive.
                let fraction =
                    ((limit - self.anchor_total) / (total - self.anchor_total)) * (1.0 - 1e-12);
                for (i, entry) in u.iter_mut().enumerate() {
                    let value = self.anchor[i] + fraction * (*entry - self.anchor[i]);
                    let value = value.clamp(self.lower[i], self.upper[i]);
                    change = change.max((value - *entry).abs());
                    *entry = value;
                }
            }
        }
        if !self.is_admissible(u) {
            // Only reachable through pathological rounding: the anchor is always admissible.
            for (entry, anchor) in u.iter_mut().zip(&self.anchor) {
                change = change.max((anchor - *entry).abs());
                *entry = *anchor;
            }
        }
        change
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn projection_is_admissible_and_idempotent(
            raw in proptest::collection::vec(-10.0f64..10.0, 4),
            half_width in proptest::collection::vec(0.1f64..3.0, 4),
            centre in proptest::collection::vec(-1.0f64..1.0, 4),
            limit_factor in 1.0f64..4.0,
        ) {
            let lower: Vec<f64> = centre.iter().zip(&half_width).map(|(c, w)| c - w).collect();
            let upper: Vec<f64> = centre.iter().zip(&half_width).map(|(c, w)| c + w).collect();
            let minimum: f64 = lower.iter().zip(&upper).map(|(l, u)| 0.0f64.clamp(*l, *u).abs()).sum();
            let limit = minimum.max(0.05) * limit_factor;
            let projector = InputProjector::new(lower, upper, Some(limit));
            let mut u = raw.clone();
            projector.project(&mut u);
            prop_assert!(projector.is_admissible(&u));
            let mut again = u.clone();
            let change = projector.project(&mut again);
            prop_assert!(change == 0.0, "admissible input changed by {change}");
            if projector.is_admissible(&raw) {
                prop_assert_eq!(u, raw);
            }
        }
    }

    #[test]
    fn non_finite_entries_become_admissible() {
        let projector = InputProjector::new(vec![-1.0; 3], vec![1.0; 3], Some(1.5));
        let mut u = [f64::NAN, f64::INFINITY, 0.9];
        projector.project(&mut u);
        assert!(projector.is_admissible(&u), "{u:?}");
    }

    #[test]
    fn hold_is_closest_box_point_to_zero() {
        let projector = InputProjector::new(vec![0.5, -2.0], vec![1.0, -1.0], Some(2.0));
        let mut u = [9.0; 2];
        projector.hold(&mut u);
        assert_eq!(u, [0.5, -1.0]);
    }
}
