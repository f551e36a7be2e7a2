//! `modelDescription.xml` (FMI 2.0, co-simulation) from a [`Model`]'s variables.

use std::fmt::Write as _;
use std::path::PathBuf;

use crate::{Model, Role, VarType};

/// The SI base-unit exponents of the units the FMUs use (`<BaseUnit>`).
const UNITS: &[(&str, &str)] = &[
    ("m", r#"m="1""#),
    ("m/s", r#"m="1" s="-1""#),
    ("m3/s", r#"m="3" s="-1""#),
    ("Pa", r#"kg="1" m="-1" s="-2""#),
    ("kg", r#"kg="1""#),
    ("rad", r#"rad="1""#),
    ("rad/s", r#"rad="1" s="-1""#),
    ("s", r#"s="1""#),
];

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A Real written so that it reads back to the same double (Rust's shortest round-trip form).
fn real(value: f64) -> String {
    format!("{value:?}")
}

/// The `modelDescription.xml` of `M`, its start values those of a model instantiated with the
/// resources folder `resources` (the files the FMU will carry), `generation_tool` named in it.
///
/// # Errors
/// The model refuses to instantiate (a resource missing or invalid), or a variable's unit has no
/// definition here.
pub fn model_description<M: Model>(
    resources: Option<PathBuf>,
    generation_tool: &str,
) -> Result<String, String> {
    let model = M::instantiate(resources)?;
    let info = M::INFO;
    let mut out = String::new();
    let w = &mut out;
    // `write!` into a String cannot fail.
    let _ = writeln!(w, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let _ = writeln!(
        w,
        r#"<fmiModelDescription fmiVersion="2.0" modelName="{id}" guid="{guid}" description="{desc}" generationTool="{tool}" variableNamingConvention="flat" numberOfEventIndicators="0">"#,
        id = info.identifier,
        guid = info.guid,
        desc = escape(info.description),
        tool = escape(generation_tool),
    );
    let _ = writeln!(
        w,
        r#"  <CoSimulation modelIdentifier="{}" canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false"/>"#,
        info.identifier
    );
    let mut used: Vec<&str> = M::VARIABLES.iter().filter_map(|v| v.unit).collect();
    used.sort_unstable();
    used.dedup();
    let _ = writeln!(w, "  <UnitDefinitions>");
    for unit in used {
        let base = UNITS
            .iter()
            .find(|(name, _)| *name == unit)
            .ok_or_else(|| format!("unit {unit:?} has no base-unit definition"))?
            .1;
        let _ = writeln!(w, r#"    <Unit name="{unit}"><BaseUnit {base}/></Unit>"#);
    }
    let _ = writeln!(w, "  </UnitDefinitions>");
    let _ = writeln!(w, "  <LogCategories>");
    let _ = writeln!(
        w,
        r#"    <Category name="logStatusError" description="a refused call: the argument, parameter or file and why"/>"#
    );
    let _ = writeln!(w, "  </LogCategories>");
    let _ = writeln!(
        w,
        r#"  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.02"/>"#
    );
    let _ = writeln!(w, "  <ModelVariables>");
    let mut outputs = Vec::new();
    for (index, v) in M::VARIABLES.iter().enumerate() {
        let (causality, variability, initial) = match (v.role, v.var_type) {
            (Role::FixedParameter, _) => ("parameter", "fixed", Some("exact")),
            (Role::Input, VarType::Real) => ("input", "continuous", None),
            (Role::Input, _) => ("input", "discrete", None),
            (Role::ContinuousOutput, _) => ("output", "continuous", Some("calculated")),
            (Role::DiscreteOutput, _) => ("output", "discrete", Some("calculated")),
        };
        if causality == "output" {
            outputs.push(index + 1);
        }
        let _ = write!(
            w,
            r#"    <ScalarVariable name="{}" valueReference="{}" description="{}" causality="{causality}" variability="{variability}""#,
            escape(v.name),
            v.value_reference,
            escape(v.description),
        );
        if let Some(initial) = initial {
            let _ = write!(w, r#" initial="{initial}""#);
        }
        let _ = writeln!(w, ">");
        let has_start = causality != "output";
        let unit = v
            .unit
            .map(|u| format!(r#" unit="{u}""#))
            .unwrap_or_default();
        let element = match v.var_type {
            VarType::Real if has_start => {
                format!(
                    r#"<Real{unit} start="{}"/>"#,
                    real(model.get_real(v.value_reference))
                )
            }
            VarType::Real => format!("<Real{unit}/>"),
            VarType::Boolean if has_start => format!(
                r#"<Boolean start="{}"/>"#,
                model.get_boolean(v.value_reference)
            ),
            VarType::Boolean => "<Boolean/>".to_owned(),
            VarType::String if has_start => format!(
                r#"<String start="{}"/>"#,
                escape(model.get_string(v.value_reference))
            ),
            VarType::String => "<String/>".to_owned(),
        };
        let _ = writeln!(w, "      {element}");
        let _ = writeln!(w, "    </ScalarVariable>");
    }
    let _ = writeln!(w, "  </ModelVariables>");
    let _ = writeln!(w, "  <ModelStructure>");
    let _ = writeln!(w, "    <Outputs>");
    for i in &outputs {
        let _ = writeln!(w, r#"      <Unknown index="{i}"/>"#);
    }
    let _ = writeln!(w, "    </Outputs>");
    let _ = writeln!(w, "    <InitialUnknowns>");
    for i in &outputs {
        let _ = writeln!(w, r#"      <Unknown index="{i}"/>"#);
    }
    let _ = writeln!(w, "    </InitialUnknowns>");
    let _ = writeln!(w, "  </ModelStructure>");
    let _ = writeln!(w, "</fmiModelDescription>");
    Ok(out)
}
