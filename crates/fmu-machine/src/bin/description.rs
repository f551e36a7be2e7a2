//! Prints the machine FMU's `modelDescription.xml` (`cargo xtask fmu` runs it).

fn main() -> std::process::ExitCode {
    fmi2::description_main::<hydraulic_arm_machine::Machine>()
}
