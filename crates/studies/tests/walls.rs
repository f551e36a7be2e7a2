//! The virtual walls' campaign, small: randomized full-stick approaches to a tilted wall from
//! random poses with random payloads of 0-500 kg and sensor noise, alternately with the cascade
//! and the unified MPC (`cargo xtask walls` runs 10 000). The truth is the plant's: the true
//! lengths' links and tool point against the wall.

use std::path::Path;

#[test]
fn randomized_approaches_stop_at_the_wall_and_slide_along_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/square");
    let report = studies::walls::run(
        &root.join("noise.ron"),
        &root.join("unified_noise.ron"),
        40,
        1,
    )
    .expect("campaign");
    let [cascade, unified] = &report.figures;
    eprintln!("{cascade:?}\n{unified:?}");
    assert!(cascade.approaches >= 15 && unified.approaches >= 15);
    // The cascade: at most 10 mm past the wall in every approach, stopped short of it by the
    // IK (its 20 mm margin), never by the supervisor's wall check.
    assert!(cascade.max_penetration_m <= 0.01, "{cascade:?}");
    assert!(
        report
            .approaches
            .iter()
            .filter(|a| a.controller == "cascade")
            .all(|a| a.penetration_m <= 0.01)
    );
    // It slides: the median approach with a part along the wall keeps most of it.
    assert!(cascade.slide_ratio[1] > 0.5, "{cascade:?}");
    // No chatter: at the wall the clearance varies by millimetres (the median approach).
    assert!(cascade.ripple_m[0] < 0.005, "{cascade:?}");
}
