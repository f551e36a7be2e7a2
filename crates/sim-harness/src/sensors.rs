//! Sensors of the simulated machine: cylinder length transducers and (hypothetical) pressure
//! transducers with zero-mean gaussian noise (thesis section 3.5: 0.2 mm and 0.5 bar standard
//! deviation), seeded so a run is reproducible.

use nalgebra::Vector4;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::error::Error;

/// Noise of the sensors. Zero standard deviations give exact measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoise {
    /// Standard deviation of each cylinder length measurement \[m\]. Thesis: 0.0002.
    pub length_std_m: f64,
    /// Standard deviation of each pressure measurement \[Pa\]. Thesis: 0.5 bar = 0.5e5 Pa.
    pub pressure_std_pa: f64,
    /// Seed of the noise generator (ChaCha8).
    pub seed: u64,
    /// Whether each length is measured on two channels (a dual-channel transducer): the
    /// second, with its own noise of `length_std_m`, reaches the controller as
    /// `Measurement::redundant_lengths`, and a length sensor's fault strikes the first channel
    /// only. Default false (one channel, as in the thesis).
    #[serde(default)]
    pub redundant_lengths: bool,
    /// Whether each valve reports its spool position (the position feedback of an
    /// electro-hydraulic actuator), with [`SPOOL_FEEDBACK_STD_M`] of noise, as
    /// `Measurement::spool_positions`. Default false (not fitted, as in the thesis).
    #[serde(default)]
    pub spool_positions: bool,
}

/// Standard deviation of a valve's spool-position feedback \[m\]: 0.5 % of the 4 mm largest
/// opening (Table 3.2), a spool LVDT's class.
pub const SPOOL_FEEDBACK_STD_M: f64 = 2e-5;

impl Default for SensorNoise {
    /// No noise.
    fn default() -> Self {
        Self {
            length_std_m: 0.0,
            pressure_std_pa: 0.0,
            seed: 0,
            redundant_lengths: false,
            spool_positions: false,
        }
    }
}

impl SensorNoise {
    /// The thesis's noisy case: 0.2 mm on lengths, 0.5 bar on pressures.
    pub fn thesis(seed: u64) -> Self {
        Self {
            length_std_m: 2e-4,
            pressure_std_pa: 0.5e5,
            seed,
            redundant_lengths: false,
            spool_positions: false,
        }
    }

    /// Checks the standard deviations (finite, non-negative); the error names the field.
    pub fn validate(&self) -> Result<(), Error> {
        for (field, v) in [
            ("sensors.length_std_m", self.length_std_m),
            ("sensors.pressure_std_pa", self.pressure_std_pa),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(field, v, "a finite standard deviation >= 0"));
            }
        }
        Ok(())
    }
}

/// The noise generator of one run.
#[derive(Debug, Clone)]
pub struct Sensors {
    rng: ChaCha8Rng,
    length: Option<Normal<f64>>,
    pressure: Option<Normal<f64>>,
}

impl Sensors {
    /// A generator for validated noise settings.
    pub fn new(noise: &SensorNoise) -> Result<Self, Error> {
        noise.validate()?;
        let normal = |std: f64| {
            if std > 0.0 {
                Normal::new(0.0, std).ok()
            } else {
                None
            }
        };
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(noise.seed),
            length: normal(noise.length_std_m),
            pressure: normal(noise.pressure_std_pa),
        })
    }

    /// Measured cylinder lengths \[m\]: the true lengths plus noise.
    pub fn measure_lengths(&mut self, lengths: &Vector4<f64>) -> Vector4<f64> {
        match &self.length {
            Some(n) => lengths.map(|l| l + n.sample(&mut self.rng)),
            None => *lengths,
        }
    }

    /// Whether the pressure sensors are noisy.
    pub fn measures_pressure(&self) -> bool {
        self.pressure.is_some()
    }

    /// One sample of pressure-sensor noise \[Pa\] (zero without noise).
    pub fn pressure_noise(&mut self) -> f64 {
        match &self.pressure {
            Some(n) => n.sample(&mut self.rng),
            None => 0.0,
        }
    }

    /// A measured pressure \[Pa\]: the true pressure plus noise.
    pub fn measure_pressure(&mut self, pressure: f64) -> f64 {
        match &self.pressure {
            Some(n) => pressure + n.sample(&mut self.rng),
            None => pressure,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_has_the_requested_spread_and_is_reproducible() -> Result<(), Error> {
        let noise = SensorNoise::thesis(7);
        let mut a = Sensors::new(&noise)?;
        let mut b = Sensors::new(&noise)?;
        let l = Vector4::new(1.0, 1.1, 1.2, 1.3);
        let n = 20_000;
        let (mut sum, mut sum2) = (0.0, 0.0);
        for _ in 0..n {
            let ma = a.measure_lengths(&l);
            assert_eq!(ma, b.measure_lengths(&l));
            let e = ma.x - l.x;
            sum += e;
            sum2 += e * e;
        }
        let mean = sum / f64::from(n);
        let std = (sum2 / f64::from(n) - mean * mean).sqrt();
        assert!(mean.abs() < 5e-6, "mean {mean}");
        assert!((std - 2e-4).abs() < 5e-6, "std {std}");
        let p = a.measure_pressure(100e5);
        assert!((p - 100e5).abs() < 5.0 * 0.5e5 && p != 100e5);
        Ok(())
    }

    #[test]
    fn zero_noise_is_exact_and_negative_noise_is_rejected() -> Result<(), Error> {
        let mut s = Sensors::new(&SensorNoise::default())?;
        let l = Vector4::new(1.0, 2.0, 3.0, 4.0);
        assert_eq!(s.measure_lengths(&l), l);
        let bad = SensorNoise {
            length_std_m: -1.0,
            ..SensorNoise::default()
        };
        let msg = Sensors::new(&bad)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(msg.contains("sensors.length_std_m"), "{msg}");
        Ok(())
    }
}
