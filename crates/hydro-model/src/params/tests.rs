//! Unit tests of the hydraulic parameters: the defaults valid and as the thesis's tables, the
//! validation naming the field, the Table 3.1 parameters by name (whole system or one
//! actuator, their errors, the setter accepting what validation accepts), RON round trips.

use super::*;

#[test]
fn defaults_are_valid_and_match_the_tables() {
    let p = HydraulicParameters::default();
    p.validate().expect("defaults valid");
    // V_d per revolution: 5.5e-4 m^3/s at full swash, a little above Qp_max = 5e-4.
    let q = p.pump.full_displacement_flow();
    assert!((q - 5.5e-4).abs() < 1e-6, "{q}");
    assert!((p.actuators[0].cylinder.area_ratio() - 1.348 / 1.963).abs() < 1e-12);
}

fn field_of(e: Error) -> String {
    match e {
        Error::InvalidParameter { field, .. } => field,
        other => panic!("expected an invalid parameter, got {other}"),
    }
}

#[test]
fn impossible_values_are_named() {
    let mut p = HydraulicParameters::default();
    p.actuators[0].cylinder.rod_side_area = 2.0e-3;
    assert_eq!(
        field_of(p.validate().expect_err("must be rejected")),
        "actuators[0].cylinder.rod_side_area"
    );

    let mut p = HydraulicParameters::default();
    p.actuators[0].valve.max_opening = 0.0;
    assert_eq!(
        field_of(p.validate().expect_err("must be rejected")),
        "actuators[0].valve.max_opening"
    );

    let mut p = HydraulicParameters::default();
    p.actuators[0].cylinder.dead_volume = -1.0;
    assert_eq!(
        field_of(p.validate().expect_err("must be rejected")),
        "actuators[0].cylinder.dead_volume"
    );

    let mut p = HydraulicParameters::default();
    p.fluid.bulk_modulus = f64::NAN;
    assert_eq!(
        field_of(p.validate().expect_err("must be rejected")),
        "fluid.bulk_modulus"
    );

    let mut p = HydraulicParameters::default();
    p.pump.displacement_limit = 1.5;
    assert_eq!(
        field_of(p.validate().expect_err("must be rejected")),
        "pump.displacement_limit"
    );

    let mut p = HydraulicParameters::default();
    p.actuators.push(ActuatorParameters::default());
    p.actuators[1].valve.area_fraction = 0.0;
    assert_eq!(
        field_of(p.validate().expect_err("must be rejected")),
        "actuators[1].valve.area_fraction"
    );

    let mut p = HydraulicParameters::default();
    p.actuators.clear();
    assert!(matches!(p.validate(), Err(Error::InvalidStructure(_))));
}

fn four_actuators() -> HydraulicParameters {
    HydraulicParameters {
        actuators: vec![ActuatorParameters::default(); 4],
        ..HydraulicParameters::default()
    }
}

#[test]
fn table_3_1_parameters_by_name_reach_every_actuator() {
    let mut p = four_actuators();
    for (k, name) in TABLE_3_1_PARAMETERS.iter().enumerate() {
        let value = 0.5 + 0.25 * k as f64 + if *name == "dp_ls" { 20e5 } else { 0.0 };
        p.set_table_3_1(name, value)
            .expect("known name, valid value");
        assert_eq!(p.get_table_3_1(name).expect("uniform"), value, "{name}");
    }
    // each name writes its own field (read back directly, not through the table)
    let a = p.actuators[3];
    assert_eq!(
        [
            a.valve.time_constant,
            p.pump.swash_time_constant,
            a.cylinder.viscous_damping,
            a.cylinder.coulomb_friction,
            p.pump.leakage,
            a.cylinder.leakage,
            p.pump.margin_pressure,
            a.cylinder.piston_mass,
            p.fluid.bulk_modulus,
        ],
        [0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 20e5 + 2.0, 2.25, 2.5]
    );
    assert!(p.actuators.iter().all(|x| *x == a), "every actuator set");
    p.validate().expect("still valid");
    // the defaults read back as the Table 3.1 nominal values
    let d = HydraulicParameters::default();
    assert_eq!(d.get_table_3_1("m_p").expect("m_p"), 10.0);
    assert_eq!(d.get_table_3_1("dp_ls").expect("dp_ls"), 20e5);
}

#[test]
fn per_actuator_table_3_1_parameters_reach_one_actuator() {
    let mut p = four_actuators();
    p.set_table_3_1_actuator(2, "tau_v", 0.07)
        .expect("known name, valid value");
    p.set_table_3_1_actuator(1, "c_l", 1e-12).expect("valid");
    let d = ActuatorParameters::default();
    assert_eq!(p.actuators[2].valve.time_constant, 0.07);
    assert_eq!(p.actuators[1].cylinder.leakage, 1e-12);
    assert_eq!(p.actuators[0], d);
    assert_eq!(p.actuators[3], d);
    assert_eq!(p.actuators[1].valve.time_constant, d.valve.time_constant);
    let before = p.clone();
    let e = p
        .set_table_3_1_actuator(3, "m_p", -1.0)
        .expect_err("negative mass");
    assert!(
        e.to_string().contains("actuators[3].cylinder.piston_mass"),
        "{e}"
    );
    for (index, name) in [(4, "tau_v"), (0, "beta")] {
        let e = p
            .set_table_3_1_actuator(index, name, 0.1)
            .expect_err("no such actuator parameter");
        assert!(matches!(e, Error::InvalidStructure(_)), "{e}");
    }
    assert!(matches!(
        p.set_table_3_1_actuator(0, "f_ext", 1.0),
        Err(Error::UnknownParameter { .. })
    ));
    assert_eq!(p, before, "rejected values change nothing");
}

#[test]
fn table_3_1_errors_name_the_parameter() {
    let mut p = four_actuators();
    let e = p
        .set_table_3_1("f_ext", 100.0)
        .expect_err("an input, not a parameter");
    assert!(
        matches!(&e, Error::UnknownParameter { name, expected } if name == "f_ext" && expected == "tau_v, tau_ls, c_v, f_c, c_s, c_l, dp_ls, m_p, beta"),
        "{e}"
    );
    assert!(p.get_table_3_1("tau").is_err());
    let e = p.set_table_3_1("m_p", -1.0).expect_err("negative mass");
    assert!(
        e.to_string()
            .contains("m_p (actuators[*].cylinder.piston_mass)")
            && e.to_string().contains("-1"),
        "{e}"
    );
    let e = p.set_table_3_1("dp_ls", 300e5).expect_err("above P_s,max");
    assert!(
        e.to_string().contains("dp_ls (pump.margin_pressure)"),
        "{e}"
    );
    assert_eq!(p, four_actuators(), "rejected values change nothing");
    // actuators that disagree: no single value
    p.actuators[2].cylinder.piston_mass = 20.0;
    let e = p.get_table_3_1("m_p").expect_err("differs");
    assert!(
        matches!(
            e,
            Error::ParameterDiffers {
                index: 2,
                first: 10.0,
                value: 20.0,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(p.get_table_3_1("c_v").expect("uniform"), 1000f64.sqrt());
    p.actuators.clear();
    assert!(matches!(
        p.get_table_3_1("m_p"),
        Err(Error::InvalidStructure(_))
    ));
    assert_eq!(p.get_table_3_1("beta").expect("system-wide"), 1.0e9);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]
    /// The setter accepts exactly the values that [`HydraulicParameters::validate`] accepts
    /// for that field, and a rejection changes nothing.
    #[test]
    fn the_setter_accepts_what_validation_accepts(
        k in 0usize..9,
        magnitude in -20.0f64..9.0,
        sign in proptest::prelude::any::<bool>(),
        special in 0usize..8,
    ) {
        let name = TABLE_3_1_PARAMETERS[k];
        let value = match special {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => 0.0,
            _ => if sign { 10f64.powf(magnitude) } else { -(10f64.powf(magnitude)) },
        };
        let mut p = four_actuators();
        // the truth: write the field directly and validate the whole set
        let mut direct = four_actuators();
        match name {
            "tau_v" => direct.actuators.iter_mut().for_each(|a| a.valve.time_constant = value),
            "tau_ls" => direct.pump.swash_time_constant = value,
            "c_v" => direct.actuators.iter_mut().for_each(|a| a.cylinder.viscous_damping = value),
            "f_c" => direct.actuators.iter_mut().for_each(|a| a.cylinder.coulomb_friction = value),
            "c_s" => direct.pump.leakage = value,
            "c_l" => direct.actuators.iter_mut().for_each(|a| a.cylinder.leakage = value),
            "dp_ls" => direct.pump.margin_pressure = value,
            "m_p" => direct.actuators.iter_mut().for_each(|a| a.cylinder.piston_mass = value),
            _ => direct.fluid.bulk_modulus = value,
        }
        let accepted = p.set_table_3_1(name, value).is_ok();
        proptest::prop_assert_eq!(accepted, direct.validate().is_ok(), "{} = {}", name, value);
        if accepted {
            proptest::prop_assert_eq!(&p, &direct);
            proptest::prop_assert_eq!(p.get_table_3_1(name).expect("uniform"), value);
        } else {
            proptest::prop_assert_eq!(&p, &four_actuators());
        }
    }
}

#[test]
fn ron_round_trip_and_errors() {
    let p = HydraulicParameters::default();
    let text =
        ron::ser::to_string_pretty(&p, ron::ser::PrettyConfig::default()).expect("serialise");
    let back = HydraulicParameters::from_ron_str(&text, "mem.ron").expect("parse");
    assert_eq!(back, p);

    let bad = text.replacen("density", "densty", 1);
    let msg = HydraulicParameters::from_ron_str(&bad, "bad.ron")
        .expect_err("must be rejected")
        .to_string();
    assert!(msg.contains("bad.ron") && msg.contains("densty"), "{msg}");

    let bad = text.replacen("stroke: 0.35", "stroke: -0.35", 1);
    let msg = HydraulicParameters::from_ron_str(&bad, "neg.ron")
        .expect_err("must be rejected")
        .to_string();
    assert!(
        msg.contains("neg.ron") && msg.contains("actuators[0].cylinder.stroke"),
        "{msg}"
    );
}
