//! Tidy checks of the workspace, in the style of rust-analyzer's `tidy` test: the rules of
//! `docs/ARCHITECTURE.md` that a compiler does not enforce, checked on every `cargo test`.
//!
//! - The crate layers: each workspace crate depends (normally) only on the workspace crates its
//!   row allows; nothing points upward.
//! - `mpc-core` and `arm-control` are embedded by machines: their dependency lists are
//!   allow-lists, and `arm-control`'s resolved tree holds nothing that simulates.
//! - Shared versions live in `[workspace.dependencies]`: a member names no version of its own.
//! - No source file is the same in two crates (one module, one place), and every declared
//!   dependency is used.
//! - Inside a crate the top-level modules form no cycle.
//! - Every library opens with its crate documentation.
//! - No issue numbers (history is in the commits), every repository path that is named exists,
//!   and files and functions stay within length budgets that may only shrink.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A workspace member: name, manifest folder, its normal and all dependencies.
struct Member {
    name: String,
    dir: PathBuf,
    normal: Vec<(String, bool)>,
    all: Vec<String>,
}

fn members() -> Vec<Member> {
    let output = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .expect("cargo metadata runs");
    assert!(output.status.success(), "cargo metadata failed");
    let json: serde_json::Value =
        serde_json::from_slice(&output.stdout).expect("cargo metadata prints JSON");
    let mut out = Vec::new();
    for p in json["packages"].as_array().expect("packages") {
        let manifest = PathBuf::from(p["manifest_path"].as_str().expect("manifest"));
        let mut normal = Vec::new();
        let mut all = Vec::new();
        for d in p["dependencies"].as_array().expect("dependencies") {
            let name = d["name"].as_str().expect("name").to_owned();
            if d["kind"].is_null() {
                normal.push((name.clone(), d["optional"].as_bool().unwrap_or(false)));
            }
            all.push(name);
        }
        out.push(Member {
            name: p["name"].as_str().expect("name").to_owned(),
            dir: manifest.parent().expect("folder").to_path_buf(),
            normal,
            all,
        });
    }
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// Which workspace crates each crate may depend on (docs/ARCHITECTURE.md, "Crates and layers").
const LAYERS: &[(&str, &[&str])] = &[
    ("config-io", &[]),
    ("mpc-core", &[]),
    ("arm-kinematics", &["config-io"]),
    ("arm-dynamics", &["arm-kinematics"]),
    ("hydro-model", &["config-io"]),
    ("ik-qp", &["arm-kinematics", "config-io"]),
    ("sensitivity", &["config-io"]),
    (
        "arm-control",
        &["arm-kinematics", "hydro-model", "ik-qp", "mpc-core"],
    ),
    (
        "sim-harness",
        &[
            "arm-control",
            "arm-dynamics",
            "arm-kinematics",
            "config-io",
            "hydro-model",
            "ik-qp",
            "mpc-core",
            "sensitivity",
        ],
    ),
    // The operator station (a web server) sits on the closed loop; only the command
    // line may run it, so no library of the project pulls in a server.
    ("operator-station", &["sim-harness"]),
    // The studies: the closed loop's questions as a library (reports, no terminal I/O).
    (
        "studies",
        &[
            "arm-control",
            "arm-dynamics",
            "arm-kinematics",
            "config-io",
            "ik-qp",
            "sensitivity",
            "sim-harness",
        ],
    ),
    (
        "xtask",
        &[
            "arm-control-ffi",
            "config-io",
            "mpc-core",
            "operator-station",
            "sensitivity",
            "sim-harness",
            "studies",
        ],
    ),
    // The controller as a C library (crates/arm-control-ffi) and as an FMU: nothing that
    // simulates (a machine's ECU links them); the machine FMU sits on the simulator. The FMI
    // glue (crates/fmi2) knows nothing of the project. No row allows the FMUs: nothing depends
    // on them.
    ("arm-control-ffi", &["arm-control", "config-io"]),
    ("fmi2", &[]),
    ("fmu-controller", &["arm-control-ffi", "config-io", "fmi2"]),
    ("fmu-machine", &["fmi2", "sim-harness"]),
    // The Python module (crates/py): a top layer like xtask; no row allows it, so nothing
    // depends on it.
    (
        "hydraulic-arm-control-py",
        &["arm-control", "mpc-core", "sensitivity", "sim-harness"],
    ),
];

#[test]
fn only_the_command_line_depends_on_the_operator_station() {
    for m in members() {
        if m.name != "xtask" {
            assert!(
                !m.all.iter().any(|dep| dep == "operator-station"),
                "{} depends on operator-station: only xtask may (it is a web server)",
                m.name
            );
        }
    }
}

#[test]
fn crates_depend_one_way_only() {
    let members = members();
    let ours: BTreeSet<&str> = members.iter().map(|m| m.name.as_str()).collect();
    for m in &members {
        let allowed = LAYERS
            .iter()
            .find(|(name, _)| *name == m.name)
            .unwrap_or_else(|| {
                panic!(
                    "{} has no row in the layer table of this test and of docs/ARCHITECTURE.md",
                    m.name
                )
            })
            .1;
        for (dep, _) in &m.normal {
            if ours.contains(dep.as_str()) {
                assert!(
                    allowed.contains(&dep.as_str()),
                    "{} depends on {dep}, which its layer does not allow (allowed: {allowed:?})",
                    m.name
                );
            }
        }
    }
}

/// The external dependencies of the crates that machines embed.
const EMBEDDED: &[(&str, &[&str])] = &[
    (
        "mpc-core",
        &["clarabel", "faer", "nalgebra", "osqp", "serde", "thiserror"],
    ),
    (
        "arm-control",
        &[
            "arm-kinematics",
            "hydro-model",
            "ik-qp",
            "mpc-core",
            "nalgebra",
            "serde",
            "thiserror",
        ],
    ),
    ("arm-control-ffi", &["arm-control", "config-io", "serde"]),
];

#[test]
fn embedded_crates_depend_only_on_their_allow_list() {
    let members = members();
    for (name, allowed) in EMBEDDED {
        let m = members
            .iter()
            .find(|m| m.name == *name)
            .unwrap_or_else(|| panic!("{name} is not a member"));
        for (dep, _) in &m.normal {
            assert!(
                allowed.contains(&dep.as_str()),
                "{name} depends on {dep}: not on its allow-list {allowed:?}"
            );
        }
    }
}

#[test]
fn the_controller_pulls_in_nothing_that_simulates() {
    // The controller, its C library and its FMU.
    for package in ["arm-control", "arm-control-ffi", "fmu-controller"] {
        controller_tree_holds_nothing_that_simulates(package);
    }
}

fn controller_tree_holds_nothing_that_simulates(package: &str) {
    let output = Command::new(env!("CARGO"))
        .args([
            "tree",
            "-p",
            package,
            "-e",
            "normal",
            "--prefix",
            "none",
            "--offline",
        ])
        .current_dir(root())
        .output()
        .expect("cargo tree runs");
    assert!(output.status.success(), "cargo tree failed");
    let tree = String::from_utf8_lossy(&output.stdout);
    for forbidden in [
        "diffsol",
        "sim-harness",
        "rayon",
        "csv",
        "sensitivity",
        "arm-dynamics",
        "rand",
        "plotters",
        "clap",
        "indicatif",
        "operator-station",
        "axum",
        "tokio",
    ] {
        // `diffsol` also stands for `diffsol-nl` and the like.
        let prefix = format!("{forbidden}-");
        assert!(
            !tree.lines().any(|l| l
                .split_whitespace()
                .next()
                .is_some_and(|name| name == forbidden || name.starts_with(&prefix))),
            "{package}'s dependency tree holds {forbidden}:\n{tree}"
        );
    }
    assert!(tree.contains("hydro-model"), "{tree}");
}

#[test]
fn members_take_their_versions_from_the_workspace() {
    for m in members() {
        let text = std::fs::read_to_string(m.dir.join("Cargo.toml")).expect("manifest");
        let mut section = String::new();
        for line in text.lines() {
            let line = line.trim();
            if line.starts_with('[') {
                section = line.to_owned();
                continue;
            }
            let dependency_section = section.ends_with("dependencies]");
            if dependency_section && !line.starts_with('#') && line.contains('=') {
                assert!(
                    line.contains("workspace = true") || line.contains(".workspace = true"),
                    "{}: `{line}` in {section} does not take its version from [workspace.dependencies]",
                    m.name
                );
            }
        }
    }
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn no_module_is_copied_into_two_crates() {
    let mut seen: BTreeMap<String, PathBuf> = BTreeMap::new();
    for m in members() {
        let mut files = Vec::new();
        rust_files(&m.dir.join("src"), &mut files);
        for file in files {
            let text = std::fs::read_to_string(&file).expect("source");
            let normalised: String = text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect::<Vec<_>>()
                .join("\n");
            // Tiny files (a `mod` line or two) may coincide.
            if normalised.len() < 400 {
                continue;
            }
            if let Some(first) = seen.insert(normalised, file.clone()) {
                panic!(
                    "{} and {} are the same module: keep one (a shared crate) and use it",
                    first.display(),
                    file.display()
                );
            }
        }
    }
}

#[test]
fn every_declared_dependency_is_used() {
    for m in members() {
        let mut files = Vec::new();
        for folder in ["src", "tests", "benches", "examples"] {
            rust_files(&m.dir.join(folder), &mut files);
        }
        let text: String = files
            .iter()
            .map(|f| std::fs::read_to_string(f).expect("source"))
            .collect();
        for dep in &m.all {
            let ident = dep.replace('-', "_");
            let used = text.contains(&format!("{ident}::"))
                || text.contains(&format!("use {ident}"))
                || text.contains(&format!("extern crate {ident}"))
                || text.contains(&format!("{ident}!"))
                || text.contains(&format!("#[{ident}"));
            assert!(
                used,
                "{} declares the dependency {dep} but no source file uses it",
                m.name
            );
        }
    }
}

#[test]
fn every_workspace_dependency_is_used_by_a_member() {
    let text = std::fs::read_to_string(root().join("Cargo.toml")).expect("workspace manifest");
    let mut section = String::new();
    let mut declared = Vec::new();
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            section = line.to_string();
        } else if section == "[workspace.dependencies]"
            && !line.is_empty()
            && !line.starts_with('#')
            && let Some((name, _)) = line.split_once('=')
        {
            declared.push(name.trim().to_string());
        }
    }
    assert!(declared.len() > 5, "no [workspace.dependencies] found");
    let used: BTreeSet<String> = members().into_iter().flat_map(|m| m.all).collect();
    for name in declared {
        assert!(
            used.contains(&name),
            "[workspace.dependencies] lists {name} but no member depends on it"
        );
    }
}

/// The top-level modules of a crate (files and folders beside lib.rs) and the modules each
/// names through `crate::` in its code (comments and doc links do not count).
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut modules = BTreeMap::new();
    let Ok(entries) = std::fs::read_dir(src) else {
        return modules;
    };
    let mut names = Vec::new();
    for entry in entries.flatten() {
        let path = entry.path();
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default()
            .to_owned();
        if name == "lib" || name == "main" {
            continue;
        }
        if path.is_dir() || path.extension().is_some_and(|e| e == "rs") {
            names.push((name, path));
        }
    }
    for (name, path) in &names {
        let mut files = Vec::new();
        if path.is_dir() {
            rust_files(path, &mut files);
        } else {
            files.push(path.clone());
        }
        // Code only: an intra-doc link to another module is not a dependency on it.
        let text: String = files
            .iter()
            .map(|f| std::fs::read_to_string(f).expect("source"))
            .flat_map(|source| {
                source
                    .lines()
                    .filter(|line| !line.trim_start().starts_with("//"))
                    .map(|line| format!("{line}\n"))
                    .collect::<Vec<_>>()
            })
            .collect();
        let uses: BTreeSet<String> = names
            .iter()
            .map(|(other, _)| other)
            .filter(|other| *other != name)
            .filter(|other| {
                text.contains(&format!("crate::{other}::"))
                    || text.contains(&format!("crate::{other};"))
                    || text.contains(&format!("crate::{other}}}"))
                    || text.contains(&format!("crate::{other},"))
            })
            .cloned()
            .collect();
        modules.insert(name.clone(), uses);
    }
    modules
}

#[test]
fn modules_form_no_cycle() {
    for m in members() {
        let graph = module_graph(&m.dir.join("src"));
        // Depth-first search for a back edge.
        fn visit(
            node: &str,
            graph: &BTreeMap<String, BTreeSet<String>>,
            path: &mut Vec<String>,
            done: &mut BTreeSet<String>,
        ) -> Option<Vec<String>> {
            if let Some(at) = path.iter().position(|n| n == node) {
                let mut cycle = path[at..].to_vec();
                cycle.push(node.to_owned());
                return Some(cycle);
            }
            if done.contains(node) {
                return None;
            }
            path.push(node.to_owned());
            for next in graph.get(node).into_iter().flatten() {
                if let Some(cycle) = visit(next, graph, path, done) {
                    return Some(cycle);
                }
            }
            path.pop();
            done.insert(node.to_owned());
            None
        }
        let mut done = BTreeSet::new();
        for node in graph.keys() {
            if let Some(cycle) = visit(node, &graph, &mut Vec::new(), &mut done) {
                // The error module is everyone's leaf; a cycle through it is a real cycle too.
                panic!("{}: modules form a cycle: {}", m.name, cycle.join(" -> "));
            }
        }
    }
}

#[test]
fn every_library_opens_with_its_documentation() {
    for m in members() {
        let lib = m.dir.join("src/lib.rs");
        if let Ok(text) = std::fs::read_to_string(&lib) {
            assert!(
                text.trim_start().starts_with("//!"),
                "{} does not open with crate documentation (`//!`)",
                lib.display()
            );
        }
    }
}

/// The README's test command (the second line of its first code block) is run, character for
/// character, by `.ci/run`, and it is `cargo xtask test` (the one entry that runs every stage).
#[test]
fn ci_runs_the_readme_test_command() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let block: Vec<&str> = readme
        .split("```sh")
        .nth(1)
        .and_then(|rest| rest.split("```").next())
        .expect("README.md opens with a ```sh block")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    assert_eq!(
        block.len(),
        2,
        "the README opens with two commands: {block:?}"
    );
    let test_line = block[1];
    assert!(test_line.starts_with("cargo xtask test"), "{test_line}");
    let ci = std::fs::read_to_string(root().join(".ci/run")).expect(".ci/run");
    let runs: Vec<&str> = ci
        .lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#') && l.starts_with("cargo "))
        .filter(|l| !l.starts_with("cargo --version"))
        .collect();
    assert_eq!(
        runs,
        [test_line],
        ".ci/run must run exactly the README's test command"
    );
}

/// The lint entries of each `[<prefix>.<tool>]` table of a manifest: `(tool, line)`, comments
/// and blank lines left out.
fn lint_entries(manifest: &str, prefix: &str) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    let mut tool: Option<String> = None;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            tool = line
                .strip_prefix(&format!("[{prefix}."))
                .and_then(|rest| rest.strip_suffix(']'))
                .map(str::to_owned);
        } else if let Some(tool) = &tool
            && !line.is_empty()
            && !line.starts_with('#')
        {
            out.insert((tool.clone(), line.to_owned()));
        }
    }
    out
}

/// The crates of the C boundary (the controller's C library, the FMI glue, the two FMUs): they
/// take raw pointers from C, so `unsafe` is allowed, under two more rules than the workspace's.
const FFI_CRATES: [&str; 4] = ["arm-control-ffi", "fmi2", "fmu-controller", "fmu-machine"];

/// Every member takes the workspace's lints, except the Python module and the crates of the C
/// boundary: the Python module's own table is the workspace's without `unsafe_code` (PyO3's
/// macros expand to FFI code that a `forbid` rejects, and a `forbid` cannot be lifted inside the
/// crate), and its hand-written source has no unsafe block, function or impl; the C boundary's
/// ([`FFI_CRATES`]) is the same plus `unsafe_op_in_unsafe_fn = "deny"` and clippy's
/// `undocumented_unsafe_blocks` (each unsafe block says why it is sound).
#[test]
fn lints_come_from_the_workspace_and_only_pyo3_writes_unsafe_code() {
    let workspace = std::fs::read_to_string(root().join("Cargo.toml")).expect("manifest");
    let mut expected = lint_entries(&workspace, "workspace.lints");
    assert!(!expected.is_empty(), "no [workspace.lints.*] tables found");
    expected.retain(|(_, line)| !line.starts_with("unsafe_code"));
    let mut ffi = expected.clone();
    ffi.insert(("rust".into(), r#"unsafe_op_in_unsafe_fn = "deny""#.into()));
    ffi.insert((
        "clippy".into(),
        r#"undocumented_unsafe_blocks = "warn""#.into(),
    ));
    for m in members() {
        let text = std::fs::read_to_string(m.dir.join("Cargo.toml")).expect("manifest");
        if FFI_CRATES.contains(&m.name.as_str()) {
            assert_eq!(
                lint_entries(&text, "lints"),
                ffi,
                "{}'s [lints] tables must be the workspace's without unsafe_code, plus the two unsafe rules",
                m.name
            );
        } else if m.name == "hydraulic-arm-control-py" {
            assert_eq!(
                lint_entries(&text, "lints"),
                expected,
                "crates/py's [lints] tables must be the workspace's without unsafe_code"
            );
            let mut files = Vec::new();
            rust_files(&m.dir.join("src"), &mut files);
            for file in files {
                let source = std::fs::read_to_string(&file).expect("source");
                for pattern in ["unsafe {", "unsafe fn", "unsafe impl", "allow(unsafe"] {
                    assert!(
                        !source.contains(pattern),
                        "{} has `{pattern}`: only PyO3's generated code may be unsafe",
                        file.display()
                    );
                }
            }
        } else {
            assert!(
                text.contains("[lints]\nworkspace = true"),
                "{} does not take `[lints] workspace = true`",
                m.name
            );
        }
    }
}

/// The text files of the repository a reader meets: sources, manifests, scenarios, docs and
/// scripts under `crates/`, `xtask/`, `docs/`, `scenarios/` and `.ci/`, and the README (build
/// output and test fixtures aside).
fn repository_text_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            let name = entry.file_name().to_string_lossy().into_owned();
            if path.is_dir() {
                if !matches!(
                    name.as_str(),
                    "target" | "fixtures" | "node_modules" | ".venv"
                ) {
                    walk(&path, out);
                }
            } else if [".rs", ".md", ".ron", ".toml", ".py", ".sh", ".c", ".h"]
                .iter()
                .any(|e| name.ends_with(e))
                || name == "run"
            {
                out.push(path);
            }
        }
    }
    let root = root();
    let mut files = vec![root.join("README.md")];
    for dir in ["crates", "xtask", "docs", "scenarios", ".ci"] {
        walk(&root.join(dir), &mut files);
    }
    files.sort();
    files
}

fn relative(path: &Path) -> String {
    let canonical = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    let (root, path) = (canonical(&root()), canonical(path));
    path.strip_prefix(&root)
        .unwrap_or(&path)
        .display()
        .to_string()
}

/// Files that still name an issue number. This list may only shrink.
const ISSUE_NUMBERS_LEFT: [&str; 0] = [];

/// History lives in the commit messages: no source, doc or scenario names an issue number
/// ("issue 14", "Issue-14"), since none of those issues is in the repository.
#[test]
fn no_issue_numbers_in_the_repository() {
    let mut found = Vec::new();
    for file in repository_text_files() {
        let name = relative(&file);
        if ISSUE_NUMBERS_LEFT.contains(&name.as_str()) || name == "xtask/tests/tidy.rs" {
            continue;
        }
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        for (n, line) in text.lines().enumerate() {
            let lower = line.to_lowercase();
            let mut rest = lower.as_str();
            while let Some(at) = rest.find("issue") {
                let after = rest[at + 5..].trim_start_matches('s');
                let after = after.strip_prefix([' ', '-']).unwrap_or(after);
                if after.starts_with(|c: char| c.is_ascii_digit()) {
                    found.push(format!("{name}:{}: {}", n + 1, line.trim()));
                    break;
                }
                rest = &rest[at + 5..];
            }
        }
    }
    assert!(
        found.is_empty(),
        "issue numbers (history goes into commit messages):\n{}",
        found.join("\n")
    );
}

/// Paths that a doc names before the file is in this branch: the safety case's page.
const PATHS_TO_COME: [&str; 1] = ["docs/safety.md"];

/// Every repository path a doc, a comment or a scenario names (`crates/...`, `docs/...`,
/// `scenarios/...`, `xtask/...`) exists; a pattern (`docs/*.md`, `unified*.ron`) is not a path.
#[test]
fn every_repository_path_that_is_named_exists() {
    let root = root();
    let is_path_char = |c: char| c.is_ascii_alphanumeric() || "_./-".contains(c);
    let mut missing = BTreeSet::new();
    for file in repository_text_files() {
        let Ok(text) = std::fs::read_to_string(&file) else {
            continue;
        };
        for prefix in ["crates/", "docs/", "scenarios/", "xtask/"] {
            for (at, _) in text.match_indices(prefix) {
                if text[..at].chars().next_back().is_some_and(is_path_char) {
                    continue;
                }
                let token: String = text[at..]
                    .chars()
                    .take_while(|c| is_path_char(*c))
                    .collect();
                let next = text[at + token.len()..].chars().next();
                if next.is_some_and(|c| "*<{$".contains(c)) {
                    continue;
                }
                let path = token.trim_end_matches(['.', '-']);
                if PATHS_TO_COME.contains(&path) || root.join(path).exists() {
                    continue;
                }
                missing.insert(format!("{}: {path}", relative(&file)));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "paths named that do not exist:\n{}",
        missing.into_iter().collect::<Vec<_>>().join("\n")
    );
}

/// The longest a source file under `crates/*/src` or `xtask/src` may be.
const FILE_LINES: usize = 1000;
/// The longest a function may be.
const FUNCTION_LINES: usize = 150;

/// Files over [`FILE_LINES`] and their budgets. A budget may only shrink: lower it when its
/// file shrinks, remove the entry when the file is within the limit, never raise one.
const FILE_BUDGETS: [(&str, usize); 0] = [];

/// Functions over [`FUNCTION_LINES`] (file, name) and their budgets, under the same rule.
const FUNCTION_BUDGETS: [(&str, &str, usize); 8] = [
    ("crates/arm-kinematics/src/robot.rs", "linkage_margins", 174),
    ("crates/hydro-model/src/model/mod.rs", "algebra", 173),
    ("crates/hydro-model/src/model/mod.rs", "jacobian", 190),
    ("crates/ik-qp/src/qp.rs", "solve", 200),
    ("crates/mpc-core/src/condensed_qp.rs", "from_problem", 193),
    ("crates/mpc-core/src/problem.rs", "from_config", 173),
    ("crates/mpc-core/src/sparse_qp.rs", "new", 232),
    ("crates/sim-harness/src/stability/map.rs", "map", 193),
];

/// The functions of a rustfmt-formatted source and their lengths in lines (from the `fn` line
/// to the closing brace at the same indentation).
fn function_lengths(text: &str) -> Vec<(String, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let trimmed = line.trim_start();
        let indent = &line[..line.len() - trimmed.len()];
        let mut rest = trimmed;
        for qualifier in [
            "pub(crate) ",
            "pub(super) ",
            "pub ",
            "const ",
            "async ",
            "unsafe ",
            "extern \"C\" ",
        ] {
            rest = rest.strip_prefix(qualifier).unwrap_or(rest);
        }
        let Some(signature) = rest.strip_prefix("fn ") else {
            continue;
        };
        let name: String = signature
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let Some(open) = (i..lines.len()).find(|&j| {
            let l = lines[j].trim_end();
            l.ends_with('{') || l.ends_with(';') || l.ends_with('}')
        }) else {
            continue;
        };
        if !lines[open].trim_end().ends_with('{') {
            continue;
        }
        let close = format!("{indent}}}");
        if let Some(end) = (open + 1..lines.len()).find(|&k| lines[k] == close) {
            out.push((name, end - i + 1));
        }
    }
    out
}

/// No source file over [`FILE_LINES`] and no function over [`FUNCTION_LINES`] lines, except
/// within the budgets above, which may only shrink.
#[test]
fn files_and_functions_stay_within_their_budgets() {
    let mut over = Vec::new();
    for m in members() {
        let mut files = Vec::new();
        rust_files(&m.dir.join("src"), &mut files);
        for file in files {
            let name = relative(&file);
            let text = std::fs::read_to_string(&file).expect("source");
            let lines = text.lines().count();
            let budget = FILE_BUDGETS
                .iter()
                .find(|(f, _)| *f == name)
                .map_or(FILE_LINES, |(_, b)| *b);
            if lines > budget {
                over.push(format!("{name}: {lines} lines (budget {budget})"));
            }
            for (function, length) in function_lengths(&text) {
                let budget = FUNCTION_BUDGETS
                    .iter()
                    .find(|(f, n, _)| *f == name && *n == function)
                    .map_or(FUNCTION_LINES, |(_, _, b)| *b);
                if length > budget {
                    over.push(format!(
                        "{name}: fn {function} is {length} lines (budget {budget})"
                    ));
                }
            }
        }
    }
    assert!(
        over.is_empty(),
        "over budget (split by concern; a budget may only shrink):\n{}",
        over.join("\n")
    );
}

#[test]
fn function_lengths_are_counted_from_fn_to_its_brace() {
    let text = "fn a() {\n    x;\n}\n\n    pub(crate) fn b(\n        y: u8,\n    ) -> u8 {\n        y\n    }\nfn c();\nfn d() {}\n";
    assert_eq!(
        function_lengths(text),
        [("a".to_owned(), 3), ("b".to_owned(), 5)]
    );
}
