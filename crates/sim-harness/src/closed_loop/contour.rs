//! The contour error: the distance from the tool to the path the operator commanded, in the x/z
//! plane, whatever the timing along it.
//!
//! The time-indexed error (`reference(t) - pose(t)`) grows with any delay the controller adds to
//! the operator's command (0.1 m/s times 100 ms is 10 mm along the path) while the tool may still
//! run exactly on the commanded geometry; the contour error measures what the operator sees: how
//! far the tool is from the line they drew. The commanded path is the polyline through the
//! operator's reference at every control step (the start pose plus the integral of the accepted,
//! unshaped command; for a predefined path, the path itself). At step k the error is the
//! distance from the tool to the nearest point of the segments of that polyline within
//! [`CONTOUR_WINDOW_S`] (plus the added delay behind) of t_k: local, so that a path that crosses
//! or retraces itself (a quick reversal) is not scored against a far part of itself, and the
//! cost stays linear in the run's length.

/// How far along the commanded path, in time, the nearest point is searched on either side of
/// the current step \[s\] (the added delay of a shaping is added behind): 2 s, 0.2 m of path at
/// the square's 0.1 m/s, ten times the largest lag of the controller.
pub const CONTOUR_WINDOW_S: f64 = 2.0;

/// The distance from the point `p` to the segment from `a` to `b` (x/z \[m\]): the orthogonal
/// distance where the foot of the perpendicular lies on the segment, else the distance to the
/// nearer end (a segment of zero length is its point).
pub fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let length_sq = d[0] * d[0] + d[1] * d[1];
    let s = if length_sq > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / length_sq).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - (a[0] + s * d[0])).hypot(p[1] - (a[1] + s * d[1]))
}

/// The contour error of every step: for the tool at `tool[k]`, the distance to the polyline
/// `path` (one point per step, the same length as `tool`) over the segments that start between
/// `k - behind` and `k + ahead` steps. A path of one point is that point. Empty for no steps.
pub fn contour_errors(
    path: &[[f64; 2]],
    tool: &[[f64; 2]],
    behind: usize,
    ahead: usize,
) -> Vec<f64> {
    let n = path.len().min(tool.len());
    (0..n)
        .map(|k| {
            if n == 1 {
                return point_segment_distance(tool[k], path[0], path[0]);
            }
            let first = k.saturating_sub(behind);
            let last = (k + ahead).min(n - 2);
            (first..=last.max(first))
                .map(|i| point_segment_distance(tool[k], path[i], path[(i + 1).min(n - 1)]))
                .fold(f64::INFINITY, f64::min)
        })
        .collect()
}

/// Largest and RMS value of the contour errors of a run \[m\] (zero for no steps).
pub fn max_and_rms(errors: &[f64]) -> (f64, f64) {
    if errors.is_empty() {
        return (0.0, 0.0);
    }
    let max = errors.iter().copied().fold(0.0, f64::max);
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    (max, rms)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_off_a_straight_segment_is_its_perpendicular_distance() {
        // Segment along the line z = x / 2 from (0, 0) to (2, 1); the point (0, 5 / 2) lies at
        // |x - 2z| / sqrt(5) = 5 / sqrt(5) = sqrt(5) from the line, foot (1, 1/2) on the segment.
        let d = point_segment_distance([0.0, 2.5], [0.0, 0.0], [2.0, 1.0]);
        assert!((d - 5f64.sqrt()).abs() < 1e-12, "{d}");
        // Past the end the distance is to the end point: (4, 1) is 2 from (2, 1).
        let d = point_segment_distance([4.0, 1.0], [0.0, 0.0], [2.0, 1.0]);
        assert!((d - 2.0).abs() < 1e-12, "{d}");
        // Before the start: (-3, -4) is 5 from (0, 0).
        let d = point_segment_distance([-3.0, -4.0], [0.0, 0.0], [2.0, 1.0]);
        assert!((d - 5.0).abs() < 1e-12, "{d}");
        // A degenerate segment is its point.
        let d = point_segment_distance([1.0, 1.0], [0.0, 0.0], [0.0, 0.0]);
        assert!((d - 2f64.sqrt()).abs() < 1e-12, "{d}");
    }

    /// The commanded path of a square's first corner at 0.1 m/s sampled every 20 ms: +x to
    /// (0.1, 0), then +z.
    fn corner() -> Vec<[f64; 2]> {
        let mut path: Vec<[f64; 2]> = (0..=50).map(|k| [0.002 * k as f64, 0.0]).collect();
        path.extend((1..=50).map(|k| [0.1, 0.002 * k as f64]));
        path
    }

    #[test]
    fn a_tool_cutting_a_corner_is_scored_by_its_distance_to_the_nearer_side() {
        let path = corner();
        // A tool on the diagonal inside the corner, (0.1 - a, a): a from both sides.
        // Outside the corner, (0.1 + a, -a): sqrt(2) a from the corner point itself.
        let a = 0.003;
        let mut tool = path.clone();
        tool[50] = [0.1 - a, a];
        tool[51] = [0.1 + a, -a];
        // And one lagging along the path exactly on it: no contour error, whatever the time.
        tool[70] = path[60];
        let errors = contour_errors(&path, &tool, 100, 100);
        assert!((errors[50] - a).abs() < 1e-12, "{}", errors[50]);
        assert!(
            (errors[51] - a * 2f64.sqrt()).abs() < 1e-12,
            "{}",
            errors[51]
        );
        assert!(errors[70].abs() < 1e-15, "{}", errors[70]);
        // Every other point is on the path.
        let others = errors
            .iter()
            .enumerate()
            .filter(|(k, _)| ![50, 51].contains(k))
            .map(|(_, e)| *e)
            .fold(0.0, f64::max);
        assert!(others < 1e-15, "{others}");
        let (max, rms) = max_and_rms(&errors);
        assert!((max - a * 2f64.sqrt()).abs() < 1e-12);
        let expected_rms = ((a * a + 2.0 * a * a) / path.len() as f64).sqrt();
        assert!((rms - expected_rms).abs() < 1e-15, "{rms} {expected_rms}");
    }

    #[test]
    fn the_search_is_local_so_a_retraced_path_does_not_hide_a_lag() {
        // Out along +x for 1 s and back: a tool 10 mm beside the return leg is 10 mm off, and one
        // on the outgoing leg seen from the window of the return leg is on the path either way.
        let mut path: Vec<[f64; 2]> = (0..=50).map(|k| [0.002 * k as f64, 0.0]).collect();
        path.extend((1..=50).map(|k| [0.1 - 0.002 * k as f64, 0.0]));
        let mut tool = path.clone();
        tool[90] = [path[90][0], 0.01];
        let errors = contour_errors(&path, &tool, 5, 5);
        assert!((errors[90] - 0.01).abs() < 1e-12);
        // A window too short to reach the point of the path the tool is at: the distance to the
        // segments inside the window (the tool at x = 0 while the window covers x in
        // [0.05, 0.07] on the outgoing leg's k = 25..35) is 0.05.
        let mut lagging = path.clone();
        lagging[30] = [0.0, 0.0];
        let errors = contour_errors(&path, &lagging, 5, 5);
        assert!((errors[30] - 0.05).abs() < 1e-12, "{}", errors[30]);
        // With the window behind long enough, the same tool is on the path.
        let errors = contour_errors(&path, &lagging, 30, 5);
        assert!(errors[30] < 1e-15);
        // One step, and none.
        assert_eq!(
            contour_errors(&[[0.0, 0.0]], &[[3.0, 4.0]], 1, 1),
            vec![5.0]
        );
        assert!(contour_errors(&[], &[], 1, 1).is_empty());
        assert_eq!(max_and_rms(&[]), (0.0, 0.0));
    }
}
