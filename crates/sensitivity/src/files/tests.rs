//! Unit tests of the SALib-compatible files: design columns by name and SALib's headerless
//! designs, errors naming file, line and column, missing outputs, shards concatenated and
//! checked, names escaped in messages, a blank line as a failed run, bounded regular-file
//! reads, design fingerprints, and tables read back bit-identical (proptest).

use super::*;
use crate::space::{Parameter, Scale};
use proptest::prelude::*;

fn space() -> ParameterSpace {
    ParameterSpace::new(vec![
        Parameter::new("a", 0.0, 1.0, Scale::Linear),
        Parameter::new("b", 1e-15, 1e-11, Scale::Log),
    ])
    .expect("valid space")
}

#[test]
fn design_columns_are_matched_by_name() -> Result<()> {
    let t = parse_design("b,a\n1e-15,0.5\n1e-13, 1\n", "d.csv", &space())?;
    assert_eq!(t.names(), ["a", "b"]);
    assert_eq!(t.row(0), &[0.5, 1e-15]);
    assert_eq!(t.row(1), &[1.0, 1e-13]);
    Ok(())
}

#[test]
fn headerless_whitespace_designs_as_salib_writes_them() -> Result<()> {
    let t = parse_design(
        "# SALib sample\n5.000000000000000000e-01 1.000000000000000000e-15\n1.0   1e-13\n",
        "salib.txt",
        &space(),
    )?;
    assert_eq!(t.rows(), 2);
    assert_eq!(t.row(1), &[1.0, 1e-13]);
    Ok(())
}

#[test]
fn design_errors_name_file_line_and_column() {
    let cases = [
        ("a,c\n0,0\n", "line 1, column 'c'"),
        ("a\n0\n", "column 'b'"),
        ("a,b\n0,1e-15\n0.5,abc\n", "d.csv, line 3, column 'b'"),
        ("a,b\n0,1e-15\n0.5,\n", "line 3, column 'b'"),
        ("a,b\n0,1e-15,3\n", "line 2"),
        ("", "empty"),
        ("a,b\n", "no rows"),
        ("0 1 2\n", "no header"),
    ];
    for (text, needle) in cases {
        let msg = parse_design(text, "d.csv", &space())
            .expect_err("bad design accepted")
            .to_string();
        assert!(msg.contains(needle), "{msg:?} should contain {needle:?}");
    }
}

#[test]
fn outputs_mark_missing_values() -> Result<()> {
    let t = parse_outputs("rise_time,rmse\n0.5,1e-3\n,2e-3\nNaN,nan\ninf,4\n", "o.csv")?;
    assert_eq!(t.names(), ["rise_time", "rmse"]);
    assert_eq!(t.row(0), &[0.5, 1e-3]);
    assert!(t.value(1, 0).is_nan() && t.value(1, 1) == 2e-3);
    assert!(t.value(2, 0).is_nan() && t.value(2, 1).is_nan());
    assert!(t.value(3, 0).is_nan());
    let salib = parse_outputs("1.5\n2.5\n", "y.txt")?;
    assert_eq!(salib.names(), ["y"]);
    let err = parse_outputs("y\n1\nfoo\n", "o.csv")
        .expect_err("text cell accepted")
        .to_string();
    assert!(err.contains("o.csv, line 3, column 'y'"), "{err}");
    Ok(())
}

#[test]
fn shards_concatenate_and_must_agree() -> Result<()> {
    let dir = std::env::temp_dir().join(format!("sensitivity-files-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|error| Error::Io {
        path: dir.clone(),
        error,
    })?;
    let write = |name: &str, text: &str| -> Result<PathBuf> {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|error| Error::Io {
            path: p.clone(),
            error,
        })?;
        Ok(p)
    };
    // Shards of a design of two rows, one row each, labelled as `morris run` labels them.
    let design = Table::new(vec!["a".into(), "b".into()], vec![0.5, 1e-13, 1.0, 1e-13])?;
    let label = |i| ShardLabel::new(Shard { index: i, count: 2 }, &design);
    let a = write("a.csv", &format!("{}\ny,z\n1,2\n", label(0)))?;
    let b = write("b.csv", &format!("{}\ny,z\n3,\n", label(1)))?;
    let c = write("c.csv", &format!("{}\nz,y\n3,4\n", label(1)))?;
    let both = read_outputs(&[a.clone(), b.clone()])?;
    assert_eq!(both.rows(), 2);
    assert_eq!(both.value(1, 0), 3.0);
    // In any order; checked against their design.
    let bits = |t: &Table| t.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let reordered = read_outputs_for(&[b.clone(), a.clone()], &design, 1 << 20)?;
    assert_eq!(bits(&reordered), bits(&both));
    let msg = read_outputs(&[a.clone(), c])
        .expect_err("different metrics accepted")
        .to_string();
    assert!(msg.contains("c.csv"), "{msg}");
    // A shard twice, a shard missing, another design, a file that says nothing.
    let other = Table::new(vec!["a".into(), "b".into()], vec![0.5, 1e-13, 1.0, 2e-13])?;
    let foreign = write(
        "foreign.csv",
        &format!(
            "{}\ny,z\n3,4\n",
            ShardLabel::new(Shard { index: 1, count: 2 }, &other)
        ),
    )?;
    let plain = write("plain.csv", "y,z\n3,4\n")?;
    for (paths, needle) in [
        (vec![a.clone(), a.clone()], "given already as"),
        (vec![b.clone()], "is shard 1/2 only"),
        (vec![a.clone(), foreign.clone()], "one split of one design"),
        (
            vec![a.clone(), plain.clone()],
            "plain.csv: does not say which rows",
        ),
    ] {
        let msg = read_outputs(&paths).expect_err(needle).to_string();
        assert!(msg.contains(needle), "{msg}");
    }
    let msg = read_outputs_for(&[foreign], &other, 1 << 20)
        .expect_err("one shard of two")
        .to_string();
    assert!(msg.contains("only"), "{msg}");
    let msg = read_outputs_for(&[a.clone(), b.clone()], &other, 1 << 20)
        .expect_err("another design")
        .to_string();
    assert!(
        msg.contains("a.csv") && msg.contains("another design"),
        "{msg}"
    );
    // A file of one design only, with the row count its label says.
    let short = write("short.csv", &format!("{}\ny,z\n", label(0)))?;
    let msg = read_outputs(&[short]).expect_err("short").to_string();
    assert!(
        msg.contains("holds design rows 0..1 (1 rows)") && msg.contains("has 0 rows"),
        "{msg}"
    );
    let bad = write(
        "bad.csv",
        "# morris-outputs shard=1/2 rows=0..5 of 2 design=fnv1a64:0\ny\n1\n",
    )?;
    let msg = read_outputs(&[bad]).expect_err("bad label").to_string();
    assert!(
        msg.contains("bad.csv, line 1") && msg.contains("malformed"),
        "{msg}"
    );
    // SALib and NumPy read a labelled file as before: the label is a comment.
    assert_eq!(
        parse_outputs(
            &std::fs::read_to_string(&a).map_err(|error| Error::Io {
                path: a.clone(),
                error
            })?,
            "a"
        )?
        .rows(),
        1
    );
    let missing = read_outputs(&[dir.join("nope.csv")])
        .expect_err("missing file accepted")
        .to_string();
    assert!(missing.contains("nope.csv"), "{missing}");
    std::fs::remove_dir_all(&dir).map_err(|error| Error::Io {
        path: dir.clone(),
        error,
    })?;
    Ok(())
}

#[test]
fn control_characters_of_names_are_escaped_in_messages() {
    // A NUL and a terminal escape in a column name, and a bad cell below it.
    let e = parse_outputs("ok,bad\u{0}\u{1b}[2J\n1,x\n", "o.csv")
        .expect_err("a bad cell")
        .to_string();
    assert!(e.contains("column 'bad\\0\\u{1b}[2J'"), "{e}");
    assert!(!e.chars().any(char::is_control), "{e:?}");
    assert_eq!(crate::error::escaped("tab\there ünï"), "tab\\there ünï");
}

#[test]
fn a_blank_line_is_a_failed_run_in_a_file_of_one_metric() -> Result<()> {
    // pandas writes a missing value of a one-column file as an empty line.
    for text in [
        "y\n1.5\n\n2.5\n\n",
        "y\r\n1.5\r\n\r\n2.5\r\n\r\n",
        "# c\ny\n1.5\n  \n2.5\n\n",
    ] {
        let t = parse_outputs(text, "o.csv")?;
        assert_eq!(t.rows(), 4, "{text:?}");
        assert_eq!(t.value(0, 0), 1.5);
        assert!(t.value(1, 0).is_nan() && t.value(3, 0).is_nan());
        assert_eq!(t.value(2, 0), 2.5);
    }
    // NumPy's header-less one-column text, space separated.
    let t = parse_outputs("1.5\n\n2.5\n", "y.txt")?;
    assert_eq!(t.rows(), 3);
    assert!(t.value(1, 0).is_nan());
    // With two metrics a blank line is not a run: refused, saying how to write one.
    let e = parse_outputs("y,z\n1,2\n\n3,4\n", "o.csv")
        .expect_err("blank line")
        .to_string();
    assert!(e.contains("o.csv, line 3") && e.contains("1 commas"), "{e}");
    // Blank lines in a design are skipped, as before.
    let d = parse_design("a,b\n0.5,1e-13\n\n1,1e-13\n", "d.csv", &space())?;
    assert_eq!(d.rows(), 2);
    Ok(())
}

#[test]
fn only_regular_files_of_bounded_size_are_read() -> Result<()> {
    let e = read_text(Path::new("/dev/zero"), 1 << 20)
        .expect_err("a device")
        .to_string();
    assert!(
        e.contains("/dev/zero") && e.contains("not a regular file"),
        "{e}"
    );
    let e = read_design(&std::env::temp_dir(), &space())
        .expect_err("a folder")
        .to_string();
    assert!(e.contains("not a regular file"), "{e}");
    let path = std::env::temp_dir().join(format!("sensitivity-read-{}.csv", std::process::id()));
    std::fs::write(&path, "\u{feff}a,b\n0.5,1e-13\n").map_err(|error| Error::Io {
        path: path.clone(),
        error,
    })?;
    // A byte-order mark (Excel's) is dropped; a file above the limit is refused.
    assert_eq!(read_design(&path, &space())?.rows(), 1);
    let e = read_design_limited(&path, &space(), 10)
        .expect_err("too large")
        .to_string();
    assert!(e.contains("more than the limit of 10 bytes"), "{e}");
    std::fs::write(&path, [b'a', 0xff, b'\n']).map_err(|error| Error::Io {
        path: path.clone(),
        error,
    })?;
    let e = read_design(&path, &space())
        .expect_err("not UTF-8")
        .to_string();
    assert!(e.contains("not UTF-8"), "{e}");
    let _ = std::fs::remove_file(&path);
    Ok(())
}

#[test]
fn fingerprints_see_every_bit_but_not_the_column_order() -> Result<()> {
    let a = Table::new(vec!["a".into(), "b".into()], vec![1.0, 2.0, 3.0, 4.0])?;
    let swapped = Table::new(vec!["b".into(), "a".into()], vec![2.0, 1.0, 4.0, 3.0])?;
    assert_eq!(fingerprint(&a), fingerprint(&swapped));
    let nudged = Table::new(
        vec!["a".into(), "b".into()],
        vec![1.0, 2.0, 3.0, f64::from_bits(4f64.to_bits() + 1)],
    )?;
    assert_ne!(fingerprint(&a), fingerprint(&nudged));
    let renamed = Table::new(vec!["a".into(), "c".into()], vec![1.0, 2.0, 3.0, 4.0])?;
    assert_ne!(fingerprint(&a), fingerprint(&renamed));
    let label = ShardLabel::new(Shard { index: 2, count: 3 }, &a);
    assert_eq!(
        ShardLabel::find(&format!("{label}\ny\n"), "x")?,
        Some(label)
    );
    assert_eq!(
        ShardLabel::find("# other\ny\n# morris-outputs nonsense\n", "x")?,
        None
    );
    Ok(())
}

proptest! {
    #[test]
    fn written_tables_read_back_bit_identical(values in proptest::collection::vec(prop_oneof![any::<f64>(), Just(f64::NAN)], 1..40)) {
        let rows = values.len() / 2;
        prop_assume!(rows > 0);
        let data: Vec<f64> = values[..rows * 2].iter().map(|v| if v.is_finite() { *v } else { f64::NAN }).collect();
        let table = Table::new(vec!["m1".into(), "m2".into()], data).expect("two columns");
        let mut buffer = Vec::new();
        write_table(&mut buffer, &table).expect("write to memory");
        let text = String::from_utf8(buffer).expect("utf-8");
        let back = parse_outputs(&text, "mem").expect("read back");
        prop_assert_eq!(back.rows(), table.rows());
        for (a, b) in back.data().iter().zip(table.data()) {
            prop_assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
        }
    }
}
