//! Agreement with SALib 1.6.0 on a design SALib made (`fixtures/salib/`, written by
//! `make_fixture.py`): 20 trajectories of 4 parameters, p = 4 levels and SALib's default step
//! Delta = p / (2 (p - 1)) = 2/3, with two test functions as the outputs. The files are read as
//! `cargo xtask morris analyze` reads them; the step is taken from the design.
//!
//! mu, mu* and sigma are deterministic and must agree to rounding. SALib's mu* confidence is a
//! bootstrap with NumPy's generator, so the draws differ; with 100 000 resamples both sit within
//! a fraction of a percent of the same limit, and the test compares them there.

use std::path::{Path, PathBuf};

use sensitivity::morris::{AnalysisSettings, Trajectories, analyze};
use sensitivity::{ParameterSpace, Result, files};

/// One parameter's SALib indices: (mu, mu_star, sigma, mu_star_conf with R = 100,
/// mu_star_conf with R = 100 000).
type Indices = (f64, f64, f64, f64, f64);

/// SALib's `morris.analyze(problem, X, Y, num_resamples=R, conf_level=0.95, num_levels=4,
/// seed=5)` for each metric and parameter, as printed by `make_fixture.py`.
const SALIB: [(&str, [Indices; 4]); 2] = [
    (
        "ishigami",
        [
            (
                7.704054111593105,
                7.704054111593105,
                6.411129528613843,
                2.8721152328417934,
                2.7389752268581797,
            ),
            (
                2.6645352591003756e-16,
                7.874999999999998,
                8.079579522670585,
                4.94852426336858e-16,
                8.694278111323556e-16,
            ),
            (
                8.881784197001253e-17,
                6.248796103333116,
                9.066706329496323,
                3.1255217332270453,
                2.743942976683467,
            ),
            (0.0, 0.0, 0.0, 0.0, 0.0),
        ],
    ),
    (
        "product",
        [
            (
                15.236724369910496,
                15.236724369910496,
                7.623523978191707,
                3.2683682704625983,
                3.2548483302386275,
            ),
            (
                2.6645352591003756e-16,
                13.15947253478581,
                13.501333945549394,
                2.9484236121574147e-15,
                7.718626514979936e-15,
            ),
            (0.0, 0.0, 0.0, 0.0, 0.0),
            (
                0.36651914291880877,
                6.963863715457373,
                8.056403369912836,
                1.5343461764374335,
                1.5991212697414403,
            ),
        ],
    ),
];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/salib")
        .join(name)
}

#[test]
fn indices_agree_with_salib_on_a_salib_design() -> Result<()> {
    let space = ParameterSpace::load(&fixture("problem.ron"))?;
    let design = files::read_design(&fixture("design.csv"), &space)?;
    let outputs = files::read_outputs(&[fixture("outputs.csv")])?;
    let trajectories = Trajectories::from_physical(&space, &design)?;
    assert_eq!(trajectories.trajectories(), 20);
    assert!((trajectories.delta().unwrap_or(f64::NAN) - 2.0 / 3.0).abs() < 1e-12);
    assert_eq!(trajectories.levels(), Some(4));

    for resamples in [100, 100_000] {
        let analysis = analyze(
            &trajectories,
            &outputs,
            &AnalysisSettings {
                resamples,
                confidence_level: 0.95,
                seed: 9,
            },
        )?;
        assert_eq!(analysis.failed_runs, 0);
        for (metric, expected) in SALIB {
            let m = analysis
                .metric(metric)
                .unwrap_or_else(|| panic!("metric {metric} missing"));
            for (idx, &(mu, mu_star, sigma, conf_100, conf_many)) in m.indices.iter().zip(&expected)
            {
                let tol = 1e-12 * mu_star.max(1.0);
                assert!(
                    (idx.mu - mu).abs() < tol,
                    "{metric}/{}: mu {} vs SALib {mu}",
                    idx.name,
                    idx.mu
                );
                assert!(
                    (idx.mu_star - mu_star).abs() < tol,
                    "{metric}/{}: mu* {} vs SALib {mu_star}",
                    idx.name,
                    idx.mu_star
                );
                assert!(
                    (idx.sigma - sigma).abs() < tol,
                    "{metric}/{}: sigma {} vs SALib {sigma}",
                    idx.name,
                    idx.sigma
                );
                assert_eq!(idx.n_effects, 20);
                if resamples == 100_000 {
                    // Both estimate the same limit; 2 % is about six standard errors of their difference.
                    assert!(
                        (idx.mu_star_conf - conf_many).abs() < 0.02 * conf_many + tol,
                        "{metric}/{}: conf {} vs SALib {conf_many}",
                        idx.name,
                        idx.mu_star_conf
                    );
                } else {
                    // 100 resamples: the half-width itself scatters by about 7 %.
                    assert!(
                        (idx.mu_star_conf - conf_100).abs() < 0.35 * conf_100 + tol,
                        "{metric}/{}: conf {} vs SALib {conf_100}",
                        idx.name,
                        idx.mu_star_conf
                    );
                }
            }
        }
    }
    Ok(())
}
