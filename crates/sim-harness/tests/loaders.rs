//! Every loader fed garbage never panics, and every error names its source: arbitrary text,
//! arbitrary bytes in a file, and valid files with random mutations (characters cut or
//! inserted, numbers replaced by odd tokens, lines dropped or repeated). A panic anywhere in
//! parsing or validation fails the property.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;
use sim_harness::arm_kinematics::Robot;
use sim_harness::hydro_model::HydraulicParameters;
use sim_harness::scenario::{Scenario, Setup};
use sim_harness::sensitivity::ParameterSpace;
use sim_harness::sensitivity::files;
use sim_harness::sensitivity::morris::Trajectories;
use sim_harness::step::StepTestParameters;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(relative: &str) -> String {
    std::fs::read_to_string(root().join(relative)).unwrap_or_else(|e| panic!("{relative}: {e}"))
}

fn temp_path(name: &str) -> PathBuf {
    static COUNTER: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!("loaders-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(format!(
        "{}-{name}",
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ))
}

/// Which file format a text is fed to.
#[derive(Debug, Clone, Copy)]
enum Format {
    Robot,
    Hydraulics,
    Scenario,
    StepTest,
    Problem,
    Design,
    Outputs,
}

const FORMATS: [Format; 7] = [
    Format::Robot,
    Format::Hydraulics,
    Format::Scenario,
    Format::StepTest,
    Format::Problem,
    Format::Design,
    Format::Outputs,
];

fn problem() -> ParameterSpace {
    ParameterSpace::from_ron_str(
        &read("crates/sensitivity/tests/fixtures/salib/problem.ron"),
        "problem.ron",
    )
    .expect("problem")
}

/// Feeds `text` to the in-memory loader of `format` (source name `fuzz.*`), then the same text
/// as a file to the file loader; an error must name its source. Returns whether it loaded.
fn feed(format: Format, text: &str) -> bool {
    let named = |result: Result<(), String>, source: &str| match result {
        Ok(()) => true,
        Err(message) => {
            assert!(
                message.contains(source),
                "{format:?}: the error does not name {source}: {message}"
            );
            false
        }
    };
    let path = temp_path("fuzz.txt");
    std::fs::write(&path, text).expect("write");
    let file = path.display().to_string();
    let ok = match format {
        Format::Robot => {
            let _ = Robot::from_ron_str(text);
            named(
                Robot::load(&path).map(|_| ()).map_err(|e| e.to_string()),
                &file,
            )
        }
        Format::Hydraulics => {
            named(
                HydraulicParameters::from_ron_str(text, "fuzz.ron")
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "fuzz.ron",
            ) && named(
                HydraulicParameters::from_ron_file(&path)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                &file,
            )
        }
        Format::Scenario => {
            let parsed = named(
                Scenario::from_ron_str(text, "fuzz.ron")
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "fuzz.ron",
            );
            // Relative robot and hydraulics paths resolve against the shipped scenarios.
            if let Ok(scenario) = Scenario::from_ron_str(text, "fuzz.ron") {
                let _ = Setup::from_scenario(scenario, &root().join("scenarios/square"));
            }
            parsed
        }
        Format::StepTest => named(
            StepTestParameters::from_ron_str(text, "fuzz.ron")
                .map(|_| ())
                .map_err(|e| e.to_string()),
            "fuzz.ron",
        ),
        Format::Problem => {
            named(
                ParameterSpace::from_ron_str(text, "fuzz.ron")
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "fuzz.ron",
            ) && named(
                ParameterSpace::load(&path)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                &file,
            )
        }
        Format::Design => {
            let space = problem();
            match files::parse_design(text, "fuzz.csv", &space) {
                Ok(table) => {
                    let _ = Trajectories::from_physical(&space, &table);
                    true
                }
                Err(e) => named(Err(e.to_string()), "fuzz.csv"),
            }
        }
        Format::Outputs => named(
            files::parse_outputs(text, "fuzz.csv")
                .map(|_| ())
                .map_err(|e| e.to_string()),
            "fuzz.csv",
        ),
    };
    let _ = std::fs::remove_file(&path);
    ok
}

fn valid(format: Format) -> String {
    read(match format {
        Format::Robot => "scenarios/robot/dxr.ron",
        Format::Hydraulics => "scenarios/hydraulics/arm.ron",
        Format::Scenario => "scenarios/square/nominal.ron",
        Format::StepTest => "scenarios/hydraulics/step_test.ron",
        Format::Problem => "scenarios/morris/thesis_table_3_1.ron",
        Format::Design => "crates/sensitivity/tests/fixtures/salib/design.csv",
        Format::Outputs => "crates/sensitivity/tests/fixtures/salib/outputs.csv",
    })
}

/// One edit of a text.
#[derive(Debug, Clone)]
enum Mutation {
    /// Cut `len` characters at fraction `at` of the text.
    Cut { at: f64, len: usize },
    /// Insert `what` at fraction `at`.
    Insert { at: f64, what: String },
    /// Replace the `n`-th number (modulo their count) by `what`.
    Number { n: usize, what: String },
    /// Drop line `n` (modulo the line count).
    DropLine { n: usize },
    /// Repeat line `n`.
    RepeatLine { n: usize },
}

const ODD_TOKENS: [&str; 16] = [
    "-1",
    "0",
    "0.0",
    "-0.0",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-320",
    "\"x\"",
    "true",
    "()",
    "[]",
    "Some(1)",
    "99999999999999999999",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (0.0..1.0f64, 1usize..40).prop_map(|(at, len)| Mutation::Cut { at, len }),
        (
            0.0..1.0f64,
            prop_oneof![
                "[(),:\\[\\]{}\"a-z0-9 \n.-]{1,12}".boxed(),
                prop::sample::select(ODD_TOKENS.to_vec())
                    .prop_map(String::from)
                    .boxed(),
            ]
        )
            .prop_map(|(at, what)| Mutation::Insert { at, what }),
        (any::<usize>(), prop::sample::select(ODD_TOKENS.to_vec())).prop_map(|(n, what)| {
            Mutation::Number {
                n,
                what: what.into(),
            }
        }),
        any::<usize>().prop_map(|n| Mutation::DropLine { n }),
        any::<usize>().prop_map(|n| Mutation::RepeatLine { n }),
    ]
}

fn char_index(text: &str, at: f64) -> usize {
    let n = text.chars().count();
    let i = ((n as f64) * at) as usize;
    text.char_indices().nth(i).map_or(text.len(), |(b, _)| b)
}

fn apply(text: &str, m: &Mutation) -> String {
    match m {
        Mutation::Cut { at, len } => {
            let start = char_index(text, *at);
            let end = text[start..]
                .char_indices()
                .nth(*len)
                .map_or(text.len(), |(b, _)| start + b);
            format!("{}{}", &text[..start], &text[end..])
        }
        Mutation::Insert { at, what } => {
            let i = char_index(text, *at);
            format!("{}{what}{}", &text[..i], &text[i..])
        }
        Mutation::Number { n, what } => {
            // Numbers: maximal runs of digits, '.', 'e', '-' starting with a digit or '-'.
            let bytes = text.as_bytes();
            let mut spans = Vec::new();
            let mut i = 0;
            while i < bytes.len() {
                let starts = bytes[i].is_ascii_digit()
                    || (bytes[i] == b'-' && bytes.get(i + 1).is_some_and(u8::is_ascii_digit));
                if starts
                    && (i == 0 || !bytes[i - 1].is_ascii_alphanumeric() && bytes[i - 1] != b'_')
                {
                    let mut j = i + 1;
                    while j < bytes.len()
                        && (bytes[j].is_ascii_digit()
                            || matches!(bytes[j], b'.' | b'e' | b'E' | b'-'))
                    {
                        j += 1;
                    }
                    spans.push((i, j));
                    i = j;
                } else {
                    i += 1;
                }
            }
            match spans.get(n % spans.len().max(1)) {
                Some(&(a, b)) => format!("{}{what}{}", &text[..a], &text[b..]),
                None => text.to_owned(),
            }
        }
        Mutation::DropLine { n } | Mutation::RepeatLine { n } => {
            let mut lines: Vec<&str> = text.lines().collect();
            if lines.is_empty() {
                return text.to_owned();
            }
            let k = n % lines.len();
            if matches!(m, Mutation::DropLine { .. }) {
                lines.remove(k);
            } else {
                lines.insert(k, lines[k]);
            }
            lines.join("\n")
        }
    }
}

#[test]
fn the_valid_files_load() {
    for format in FORMATS {
        assert!(feed(format, &valid(format)), "{format:?}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}", format in prop::sample::select(FORMATS.to_vec())) {
        feed(format, &text);
    }

    #[test]
    fn ron_like_text_never_panics(
        text in "[(),:\\[\\]{}\"a-z_0-9 .\n-]{0,200}",
        format in prop::sample::select(FORMATS.to_vec())
    ) {
        feed(format, &text);
    }

    #[test]
    fn arbitrary_bytes_in_a_file_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let path = temp_path("bytes.bin");
        std::fs::write(&path, &bytes).expect("write");
        let file = path.display().to_string();
        let space = problem();
        let messages = [
            Robot::load(&path).err().map(|e| e.to_string()),
            HydraulicParameters::from_ron_file(&path).err().map(|e| e.to_string()),
            Scenario::load(&path).err().map(|e| e.to_string()),
            Setup::load(&path).err().map(|e| e.to_string()),
            StepTestParameters::from_ron_file(&path).err().map(|e| e.to_string()),
            ParameterSpace::load(&path).err().map(|e| e.to_string()),
            files::read_design(&path, &space).err().map(|e| e.to_string()),
            files::read_outputs(std::slice::from_ref(&path)).err().map(|e| e.to_string()),
        ];
        let _ = std::fs::remove_file(&path);
        for message in messages.into_iter().flatten() {
            prop_assert!(message.contains(&file), "{message}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn mutated_valid_files_never_panic(
        format in prop::sample::select(FORMATS.to_vec()),
        mutations in prop::collection::vec(mutation(), 1..4)
    ) {
        let mut text = valid(format);
        for m in &mutations {
            text = apply(&text, m);
        }
        let ok = feed(format, &text);
        if std::env::var_os("SHOW_FUZZ").is_some() {
            eprintln!("{format:?} {ok} {mutations:?}");
        }
    }

    #[test]
    fn mutated_fault_cases_never_panic(
        case in prop::sample::select(vec!["sensor_nan", "pump_half_flow", "solver_time_limit", "cartesian_limit"]),
        mutations in prop::collection::vec(mutation(), 1..3)
    ) {
        let mut text = read(&format!("scenarios/faults/{case}.ron"));
        for m in &mutations {
            text = apply(&text, m);
        }
        if let Ok(scenario) = Scenario::from_ron_str(&text, "fuzz.ron") {
            let _ = Setup::from_scenario(scenario, &root().join("scenarios/faults"));
        } else if let Err(e) = Scenario::from_ron_str(&text, "fuzz.ron") {
            prop_assert!(e.to_string().contains("fuzz.ron"), "{e}");
        }
    }
}
