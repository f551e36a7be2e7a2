//! The checked-in header `include/arm_control.h` is what cbindgen generates from this crate
//! now: a change to the C API that was not regenerated fails here. `ARM_CONTROL_FFI_BLESS=1`
//! rewrites the header.

use std::path::Path;

#[test]
fn the_checked_in_header_is_what_cbindgen_generates() {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config =
        cbindgen::Config::from_file(crate_dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_crate(crate_dir)
        .with_config(config)
        .generate()
        .expect("cbindgen generates the header");
    let mut generated = Vec::new();
    bindings.write(&mut generated);
    let generated = String::from_utf8(generated).expect("UTF-8 header");
    let path = crate_dir.join("include/arm_control.h");
    if std::env::var_os("ARM_CONTROL_FFI_BLESS").is_some() {
        std::fs::write(&path, &generated).expect("write the header");
    }
    let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        checked_in == generated,
        "include/arm_control.h is out of date: run ARM_CONTROL_FFI_BLESS=1 cargo test -p arm-control-ffi --test header"
    );
    for name in [
        "hac_controller_new",
        "hac_controller_reset",
        "hac_controller_step",
        "hac_controller_report",
        "hac_controller_free",
        "hac_controller_operator_stop",
        "HAC_OK",
        "HAC_FITTED_ALL_PRESSURES",
    ] {
        assert!(generated.contains(name), "the header declares {name}");
    }
}
