//! Helpers shared by the integration tests.
#![allow(dead_code)]

use proptest::test_runner::{Config, RngSeed};

/// Property-test configuration: `cases` cases from a fixed seed (the suite must give the same
/// answer on every run, in CI too) and no regression files written into the source tree.
pub fn config(cases: u32) -> Config {
    Config {
        cases,
        rng_seed: RngSeed::Fixed(0x6d70_635f_636f_7265),
        failure_persistence: None,
        ..Config::default()
    }
}
