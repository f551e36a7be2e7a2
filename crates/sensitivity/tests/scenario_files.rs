//! The example problem files in `scenarios/morris/` load, validate and mean what they say.

use std::path::{Path, PathBuf};

use sensitivity::{OatDesign, ParameterSpace, Result, Scale};

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenarios/morris")
        .join(name)
}

#[test]
fn thesis_table_3_1_space() -> Result<()> {
    let space = ParameterSpace::load(&scenario("thesis_table_3_1.ron"))?;
    assert_eq!(
        space.names(),
        [
            "tau_v", "tau_ls", "c_v", "f_c", "c_s", "c_l", "dp_ls", "m_p", "beta", "f_ext"
        ]
    );
    let log: Vec<bool> = space
        .parameters()
        .iter()
        .map(|p| p.scale == Scale::Log)
        .collect();
    assert_eq!(
        log,
        [
            false, false, true, true, true, true, false, true, false, true
        ]
    );
    // Nominal values (section 3.1.2), SI units: dP_LS = 20 bar, F_ext = 100 N.
    let nominal = space.nominal();
    let expected = [
        0.125,
        0.325,
        1000f64.sqrt(),
        1000f64.sqrt(),
        1e-13,
        1e-13,
        2.0e6,
        10.0,
        1.0e9,
        100.0,
    ];
    for ((n, e), name) in nominal.iter().zip(expected).zip(space.names()) {
        assert!(
            (n - e).abs() <= 1e-12 * e,
            "{name}: nominal {n}, expected {e}"
        );
    }
    // Each range runs from the smallest to the largest listed value, and the OAT design has the
    // nominal run plus one run per listed value.
    for p in space.parameters() {
        assert_eq!(p.values.first(), Some(&p.min), "{}", p.name);
        assert_eq!(p.values.last(), Some(&p.max), "{}", p.name);
    }
    let oat = OatDesign::from_listed_values(&space, 3)?;
    assert_eq!(
        oat.points().rows(),
        1 + 4 + 4 + 4 + 4 + 5 + 5 + 5 + 3 + 3 + 5
    );
    Ok(())
}

#[test]
fn sobol_g_space() -> Result<()> {
    let space = ParameterSpace::load(&scenario("sobol_g.ron"))?;
    assert_eq!(space.len(), 10);
    assert!(
        space
            .parameters()
            .iter()
            .all(|p| p.min == 0.0 && p.max == 1.0 && p.scale == Scale::Linear)
    );
    Ok(())
}
