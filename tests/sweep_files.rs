//! Sweep files: the bad-input corpus, job identity under units, expansion modes, replicas and
//! snapshots of every shipped sweep's job list.

use kphi::sweep::params::Value;
use kphi::sweep::{self, parse, replica_seed, ExpandOptions};
use std::path::Path;

fn expand(text: &str) -> sweep::Sweep {
    parse("test.toml", text, ExpandOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_bad_sweep_fails_with_its_stated_error() {
    let dir = Path::new("tests/data/sweeps/bad");
    let mut count = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        // Lossy: the corpus holds a file that is not UTF-8 on purpose.
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).to_string();
        let expected = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# error: "))
            .unwrap_or_else(|| panic!("{} lacks '# error:'", path.display()));
        let error = sweep::load(&path, ExpandOptions::default())
            .expect_err(&format!("{} should fail", path.display()));
        let message = error.to_string();
        assert!(
            message.contains(expected.trim()),
            "{}: expected '{}', got '{}'",
            path.display(),
            expected,
            message
        );
        assert!(
            message.starts_with(&path.display().to_string()),
            "{message} should name the file"
        );
        assert!(
            error.line >= 1 && error.column >= 1,
            "{message}: line/column"
        );
        count += 1;
    }
    assert!(count >= 80, "the corpus has {count} cases");
}

#[test]
fn errors_point_at_the_offending_line_and_column() {
    let text = "name = \"x\"\n[base]\npreset = \"smoke\"\ngrain.restitution = 1.5\n";
    let e = parse("f.toml", text, ExpandOptions::default()).unwrap_err();
    // The column is that of the key's last component.
    assert_eq!((e.line, e.column), (4, 7));
    assert_eq!(e.key, "grain.restitution");
    assert_eq!(e.value, "1.5");
    assert!(e
        .to_string()
        .starts_with("f.toml:4:7: grain.restitution = 1.5: "));
}

fn key_with(value: &str) -> String {
    let text =
        format!("name = \"x\"\n[base]\npreset = \"reduced\"\ncontainer.diameter = {value}\n");
    expand(&text).jobs[0].key.clone()
}

fn experiment_diameter_key(value: &str) -> String {
    let text = format!("name = \"x\"\n[base]\npreset = \"paper-experiment\"\npenetration.target_depth = \"20 mm\"\ngrain.diameter = {value}\n");
    expand(&text).jobs[0].key.clone()
}

fn speed_key(value: &str) -> String {
    let text = format!("name = \"x\"\n[base]\npreset = \"reduced\"\nintruder.speed = {value}\n");
    expand(&text).jobs[0].key.clone()
}

fn diameter_key(value: &str) -> String {
    let text = format!("name = \"x\"\n[base]\npreset = \"reduced\"\ngrain.diameter = {value}\n");
    expand(&text).jobs[0].key.clone()
}

#[test]
fn equal_values_in_any_unit_give_one_job_key() {
    // 1 ≡ 1.0 ≡ "1000 mm" ≡ "1 m" (container diameter in metres)
    let reference = key_with("1");
    for v in ["1.0", "\"1000 mm\"", "\"1 m\"", "\"100 cm\"", "\"1e3 mm\""] {
        assert_eq!(key_with(v), reference, "{v}");
    }
    // "9 mm" ≡ 0.009 ≡ "0.9 cm" (9 × 0.001 in floating point is 0.009000000000000001)
    let reference = experiment_diameter_key("0.009");
    assert_eq!(experiment_diameter_key("\"9 mm\""), reference);
    assert_eq!(experiment_diameter_key("\"0.9 cm\""), reference);
    assert_ne!(
        9.0 * 0.001,
        0.009,
        "the float product really is off by one ulp"
    );
    // "1.4 cm/s" ≡ "14 mm/s"
    assert_eq!(speed_key("\"1.4 cm/s\""), speed_key("\"14 mm/s\""));
    assert_eq!(speed_key("\"1.4 cm/s\""), speed_key("0.014"));
    // densities and moduli
    let d = |v: &str| {
        expand(&format!(
            "name = \"x\"\n[base]\npreset = \"reduced\"\ngrain.density = {v}\n"
        ))
        .jobs[0]
            .key
            .clone()
    };
    assert_eq!(d("\"2.5 g/cm^3\""), d("\"2500 kg/m^3\""));
    assert_eq!(d("2500"), d("\"2500 kg/m^3\""));
    // a different value gives a different key
    assert_ne!(diameter_key("\"3 mm\""), diameter_key("\"3.1 mm\""));
    // the preset name is not part of the identity: reduced with its own diameter is reduced
    assert_eq!(
        diameter_key("\"3 mm\""),
        expand("name = \"x\"\n[base]\npreset = \"reduced\"\n").jobs[0].key
    );
}

#[test]
fn expansion_modes_and_replicas() {
    let text = r#"
name = "modes"
[base]
preset = "quick"
seed = 5
[[study]]
name = "oat"
mode = "one-at-a-time"
replicas = 2
[study.vary]
"friction.grain_grain" = [0.3, 0.7]
"grain.restitution" = [0.5]
[[study]]
name = "grid"
mode = "grid"
[study.base]
"grain.diameter" = "3.5 mm"
[study.vary]
"friction.grain_grain" = [0.3, 0.7]
"grain.restitution" = [0.5, 0.9]
[[study]]
name = "zip"
mode = "zip"
[study.vary]
"friction.grain_grain" = [0.3, 0.7]
"grain.restitution" = [0.5, 0.9]
"#;
    let s = expand(text);
    let by_study = |name: &str| {
        s.jobs
            .iter()
            .filter(|j| j.study == name)
            .collect::<Vec<_>>()
    };
    // one-at-a-time: baseline + 3 values, each with 2 replicas
    assert_eq!(by_study("oat").len(), 8);
    assert_eq!(by_study("grid").len(), 4);
    assert_eq!(by_study("zip").len(), 2);
    let oat = by_study("oat");
    let seeds: Vec<u64> = oat
        .iter()
        .map(|j| match j.params["seed"] {
            Value::Integer(s) => s,
            _ => 0,
        })
        .collect();
    assert_eq!(seeds[0], 5, "replica 0 keeps the base seed");
    assert_eq!(seeds[1], replica_seed(5, 1));
    assert_ne!(seeds[1], 5);
    // the study's own baseline applies
    assert!(by_study("grid")
        .iter()
        .all(|j| j.params["grain.diameter"] == Value::Number(0.0035)));
    // the same point in two studies is one job key (zip (0.3, 0.5) = oat's restitution point? no:
    // zip (0.3, 0.5) also sets μ = 0.3; the grid has a different diameter)
    let zip_first = &by_study("zip")[0];
    assert_eq!(
        zip_first.parameter,
        "friction.grain_grain,grain.restitution"
    );
    assert_eq!(zip_first.value.as_deref(), Some("0.3,0.5"));
    // the oat baseline equals a plain quick job with seed 5
    let plain = expand("name = \"p\"\n[base]\npreset = \"quick\"\nseed = 5\n");
    assert_eq!(oat[0].key, plain.jobs[0].key);
    // seeds derive from integers only: large seeds survive exactly
    let big = expand("name = \"b\"\n[base]\npreset = \"quick\"\nseed = \"18446744073709551615\"\n");
    assert_eq!(big.jobs[0].params["seed"], Value::Integer(u64::MAX));
}

#[test]
fn max_jobs_is_enforced_unless_forced() {
    let text = "name = \"m\"\nmax_jobs = 3\n[base]\npreset = \"quick\"\n[[study]]\n[study.vary]\n\"friction.grain_grain\" = [0.1, 0.2, 0.3, 0.4]\n";
    assert!(parse("m.toml", text, ExpandOptions::default()).is_err());
    assert_eq!(
        parse("m.toml", text, ExpandOptions { force: true })
            .unwrap()
            .jobs
            .len(),
        4
    );
}

fn snapshot(s: &sweep::Sweep) -> String {
    let mut out = format!(
        "campaign {} ({} jobs, {} distinct)\n",
        s.name,
        s.jobs.len(),
        s.unique_job_count()
    );
    for j in &s.jobs {
        out.push_str(&format!(
            "{} {} [{}] {}={} replica {}\n",
            j.key,
            j.preset,
            j.study,
            if j.parameter.is_empty() {
                "baseline"
            } else {
                &j.parameter
            },
            j.value.clone().unwrap_or_default(),
            j.replica
        ));
    }
    out
}

/// Every shipped sweep parses, and its job list matches the committed insta snapshot in
/// `tests/data/expansions/` (`INSTA_UPDATE=always cargo test --release --test sweep_files`, or
/// `cargo insta review`, after an intended change such as a kernel model version bump).
#[test]
fn shipped_sweeps_expand_to_their_snapshots() {
    let mut seen = 0;
    for entry in std::fs::read_dir("sweeps").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let s = sweep::load(&path, ExpandOptions { force: true }).unwrap_or_else(|e| panic!("{e}"));
        let name = path.file_stem().unwrap().to_string_lossy().to_string();
        let actual = snapshot(&s);
        insta::with_settings!({
            snapshot_path => "data/expansions",
            prepend_module_to_snapshot => false,
            description => format!("expansion of {}", path.display()),
            omit_expression => true,
        }, {
            insta::assert_snapshot!(name, actual);
        });
        seen += 1;
    }
    assert!(seen >= 2);
}

#[test]
fn exact_decimal_parsing() {
    use kphi::sweep::units::{parse_quantity, Decimal, Dimension};
    assert_eq!(parse_quantity("9 mm", Dimension::Length).unwrap(), 0.009);
    assert_eq!(parse_quantity("1.4 cm", Dimension::Length).unwrap(), 0.014);
    assert_eq!(parse_quantity("2 cm/s", Dimension::Speed).unwrap(), 0.02);
    assert_eq!(parse_quantity("1 MPa", Dimension::Pressure).unwrap(), 1e6);
    assert_eq!(
        parse_quantity("2.5e-3 m", Dimension::Length).unwrap(),
        0.0025
    );
    assert_eq!(
        parse_quantity("-0.5", Dimension::Dimensionless).unwrap(),
        -0.5
    );
    assert!(parse_quantity("3 kg", Dimension::Length).is_err());
    assert_eq!(
        Decimal::parse("001.2300").unwrap(),
        Decimal {
            negative: false,
            digits: "123".into(),
            exponent: -2
        }
    );
    // every millimetre value from 1 to 199 equals its metre literal exactly
    for mm in 1..200 {
        let from_unit = parse_quantity(&format!("{mm} mm"), Dimension::Length).unwrap();
        let literal: f64 = format!("0.{mm:03}").parse().unwrap();
        assert_eq!(from_unit, literal, "{mm} mm");
    }
}

/// −0 and 0 are one canonical number: one job key (they were two).
#[test]
fn signed_zero_gives_one_job_key() {
    let with = |value: &str| {
        expand(&format!(
            "name = \"z\"\n[base]\npreset = \"smoke\"\nfriction.grain_grain = {value}\n"
        ))
        .jobs[0]
            .key
            .clone()
    };
    assert_eq!(with("-0.0"), with("0"));
    assert_eq!(with("\"-0\""), with("0"));
}

fn grid_of(keys: &[(&str, usize)]) -> String {
    let mut text = String::from(
        "name = \"big\"\n[base]\npreset = \"quick\"\n[[study]]\nname = \"g\"\n[study.vary]\n",
    );
    for (key, n) in keys {
        let values: Vec<String> = (0..*n)
            .map(|i| format!("{}", 0.1 + i as f64 * 1e-6))
            .collect();
        text.push_str(&format!("\"{key}\" = [{}]\n", values.join(", ")));
    }
    text
}

/// Expansions are counted (with checked arithmetic) before anything is built: a grid of
/// 100 × 100 × 1000 is refused without --force and above the hard cap of 10⁶ with it, and one
/// whose count overflows u64 is refused instead of exhausting memory (it used to abort).
#[test]
fn huge_expansions_are_refused_before_they_are_built() {
    let keys = [
        ("friction.grain_grain", 100),
        ("friction.grain_intruder", 100),
        ("friction.grain_wall", 1000),
    ];
    let text = grid_of(&keys);
    for force in [false, true] {
        let e = parse("big.toml", &text, ExpandOptions { force }).unwrap_err();
        assert!(e.to_string().contains("10000000 jobs"), "{e}");
    }
    let e = parse("big.toml", &text, ExpandOptions { force: true }).unwrap_err();
    assert!(e.to_string().contains("even with --force"), "{e}");
    let overflow = grid_of(&[
        ("friction.grain_grain", 10_000),
        ("friction.grain_intruder", 10_000),
        ("friction.grain_wall", 10_000),
        ("friction.rolling", 10_000),
        ("friction.rolling_wall", 10_000),
    ]);
    let e = parse("o.toml", &overflow, ExpandOptions { force: true }).unwrap_err();
    assert!(
        e.to_string().contains("more jobs than can be counted"),
        "{e}"
    );
    let long = grid_of(&[("friction.grain_grain", 10_001)]);
    let e = parse("l.toml", &long, ExpandOptions { force: true }).unwrap_err();
    assert!(e.to_string().contains("at most 10000 values"), "{e}");
}

/// A sweep file is read with a size limit (so `/dev/zero` ends at once) and must be UTF-8; the
/// error names the first bad byte.
#[test]
fn oversized_and_non_utf8_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.toml");
    std::fs::write(&big, vec![b'#'; (1 << 20) + 10]).unwrap();
    let e = sweep::load(&big, ExpandOptions::default()).unwrap_err();
    assert!(e.to_string().contains("larger than 1024 KiB"), "{e}");
    if Path::new("/dev/zero").exists() {
        let e = sweep::load(Path::new("/dev/zero"), ExpandOptions::default()).unwrap_err();
        assert!(e.to_string().contains("larger than"), "{e}");
    }
    let bad = dir.path().join("latin1.toml");
    std::fs::write(&bad, b"name = \"x\"\n# caf\xe9\n").unwrap();
    let e = sweep::load(&bad, ExpandOptions::default()).unwrap_err();
    assert_eq!((e.line, e.column), (2, 6), "{e}");
    assert!(e.to_string().contains("0xe9"), "{e}");
}
