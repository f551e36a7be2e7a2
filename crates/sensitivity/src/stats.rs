//! Small statistics helpers: a one-pass mean and variance, the standard normal quantile, and a
//! value-stable random integer draw.

use rand::Rng;

/// Running mean and sum of squared deviations (Welford's algorithm). Identical inputs give a
/// mean equal to the input and a variance of exactly zero, which the two-pass formula does not
/// guarantee in floating point.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Moments {
    count: usize,
    mean: f64,
    squared_deviations: f64,
}

impl Moments {
    /// Adds one observation.
    pub(crate) fn push(&mut self, value: f64) {
        self.count += 1;
        let delta = value - self.mean;
        let n = self.count as f64;
        self.mean += delta / n;
        self.squared_deviations += delta * (value - self.mean);
    }

    /// The number of observations.
    pub(crate) fn count(&self) -> usize {
        self.count
    }

    /// The mean; NaN without observations.
    pub(crate) fn mean(&self) -> f64 {
        if self.count == 0 { f64::NAN } else { self.mean }
    }

    /// The sample standard deviation (denominator `n - 1`); NaN with fewer than two observations.
    pub(crate) fn sample_std(&self) -> f64 {
        if self.count < 2 {
            return f64::NAN;
        }
        let denominator = (self.count - 1) as f64;
        (self.squared_deviations / denominator).sqrt()
    }
}

/// The standard normal quantile `Phi^-1(p)` for `0 < p < 1` (Wichura's algorithm AS 241,
/// PPND16, relative accuracy about 1e-16). Returns NaN outside `(0, 1)`.
// The coefficients are kept exactly as published.
#[allow(clippy::excessive_precision)]
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 8] = [
        3.387_132_872_796_366_608,
        1.331_416_678_917_843_774_5e2,
        1.971_590_950_306_551_442_7e3,
        1.373_169_376_550_946_112_5e4,
        4.592_195_393_154_987_145_7e4,
        6.726_577_092_700_870_085_3e4,
        3.343_057_558_358_812_810_5e4,
        2.509_080_928_730_122_672_7e3,
    ];
    const B: [f64; 8] = [
        1.0,
        4.231_333_070_160_091_125_2e1,
        6.871_870_074_920_579_083e2,
        5.394_196_021_424_751_107_7e3,
        2.121_379_430_158_659_586_7e4,
        3.930_789_580_009_271_061e4,
        2.872_908_573_572_194_267_4e4,
        5.226_495_278_852_854_561e3,
    ];
    const C: [f64; 8] = [
        1.423_437_110_749_683_577_34,
        4.630_337_846_156_545_295_9,
        5.769_497_221_460_691_405_5,
        3.647_848_324_763_204_605_04,
        1.270_458_252_452_368_382_58,
        2.417_807_251_774_506_117_7e-1,
        2.272_384_498_926_918_458_33e-2,
        7.745_450_142_783_414_076_4e-4,
    ];
    const D: [f64; 8] = [
        1.0,
        2.053_191_626_637_758_821_87,
        1.676_384_830_183_803_849_4,
        6.897_673_349_851_000_045_5e-1,
        1.481_039_764_274_800_745_9e-1,
        1.519_866_656_361_645_719_66e-2,
        5.475_938_084_995_344_946e-4,
        1.050_750_071_644_416_843_24e-9,
    ];
    const E: [f64; 8] = [
        6.657_904_643_501_103_777_2,
        5.463_784_911_164_114_369_9,
        1.784_826_539_917_291_335_8,
        2.965_605_718_285_048_912_3e-1,
        2.653_218_952_657_612_309_3e-2,
        1.242_660_947_388_078_438_6e-3,
        2.711_555_568_743_487_578_15e-5,
        2.010_334_399_292_288_132_65e-7,
    ];
    const F: [f64; 8] = [
        1.0,
        5.998_322_065_558_879_376_9e-1,
        1.369_298_809_227_358_053_1e-1,
        1.487_536_129_085_061_485_25e-2,
        7.868_691_311_456_132_591e-4,
        1.846_318_317_510_054_681_8e-5,
        1.421_511_758_316_445_888_7e-7,
        2.044_263_103_389_939_785_64e-15,
    ];
    fn poly(c: &[f64; 8], x: f64) -> f64 {
        c.iter().rev().fold(0.0, |acc, &ci| acc * x + ci)
    }
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180_625 - q * q;
        return q * poly(&A, r) / poly(&B, r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let mut r = (-tail.ln()).sqrt();
    let value = if r <= 5.0 {
        r -= 1.6;
        poly(&C, r) / poly(&D, r)
    } else {
        r -= 5.0;
        poly(&E, r) / poly(&F, r)
    };
    if q < 0.0 { -value } else { value }
}

/// A uniform integer in `0..n` (`n >= 1`) by Lemire's widening multiply with rejection.
/// Written out here rather than taken from `rand`'s range sampling so that a design made from
/// a seed stays the same across `rand` releases (only the ChaCha stream must stay fixed).
pub(crate) fn uniform_below<R: Rng + ?Sized>(rng: &mut R, n: u64) -> u64 {
    debug_assert!(n >= 1);
    let threshold = n.wrapping_neg() % n;
    loop {
        let m = u128::from(rng.next_u64()) * u128::from(n);
        // The low 64 bits decide rejection; the high 64 bits are the draw.
        let low = m as u64;
        if low >= threshold {
            return (m >> 64) as u64;
        }
    }
}

/// `uniform_below` for indices.
pub(crate) fn uniform_index<R: Rng + ?Sized>(rng: &mut R, n: usize) -> usize {
    // The draw is below n, so it fits back into usize.
    uniform_below(rng, n as u64) as usize
}

/// Shuffles `items` in place (Fisher-Yates with [`uniform_index`]).
pub(crate) fn shuffle<T, R: Rng + ?Sized>(rng: &mut R, items: &mut [T]) {
    for i in (1..items.len()).rev() {
        let j = uniform_index(rng, i + 1);
        items.swap(i, j);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn normal_quantile_matches_scipy() {
        // scipy.stats.norm.ppf at these probabilities (scipy 1.17).
        let cases = [
            (0.975, 1.959_963_984_540_054),
            (0.995, 2.575_829_303_548_900_4),
            (0.9, 1.281_551_565_544_600_4),
            (0.5, 0.0),
            (0.841_344_746_068_542_9, 1.0),
            (0.025, -1.959_963_984_540_054_5),
            (1e-10, -6.361_340_902_404_056),
            (1e-300, -37.047_096_299_361_2),
        ];
        for (p, expected) in cases {
            let got = normal_quantile(p);
            assert!(
                (got - expected).abs() <= 1e-14 * expected.abs().max(1.0),
                "ppf({p}) = {got}, expected {expected}"
            );
        }
        assert!(
            normal_quantile(0.0).is_nan()
                && normal_quantile(1.0).is_nan()
                && normal_quantile(f64::NAN).is_nan()
        );
    }

    #[test]
    fn moments_of_identical_values_are_exact() {
        let mut m = Moments::default();
        for _ in 0..1000 {
            m.push(0.1 + 0.2);
        }
        assert_eq!(m.mean(), 0.1 + 0.2);
        assert_eq!(m.sample_std(), 0.0);
        let mut m = Moments::default();
        for v in [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0] {
            m.push(v);
        }
        assert!((m.mean() - 5.0).abs() < 1e-15);
        assert!((m.sample_std() - (32.0f64 / 7.0).sqrt()).abs() < 1e-14);
    }

    #[test]
    fn uniform_draws_cover_the_range_evenly() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut counts = [0usize; 6];
        for _ in 0..60_000 {
            counts[uniform_index(&mut rng, 6)] += 1;
        }
        // Each count is Binomial(60000, 1/6): mean 10000, sd 91. Six sd is a loose, sure bound.
        for c in counts {
            assert!((9_450..=10_550).contains(&c), "{counts:?}");
        }
        let mut items: Vec<usize> = (0..10).collect();
        shuffle(&mut rng, &mut items);
        let mut sorted = items.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
    }
}
