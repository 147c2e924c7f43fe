//! The invariants of ARCHITECTURE.md, checked on the source tree: SQL and its binding live only
//! in `src/db`; `src/dem` imports nothing else of the crate; only `src/cli` prints; files stay
//! short unless ARCHITECTURE.md names them; the kernel's state types (Simulation, Particles,
//! Clumps) have no public fields. Each rule is also run on a planted violation, so a checker
//! that silently stopped matching would fail here too.

use std::path::{Path, PathBuf};

/// The longest a source file may be without an entry in ARCHITECTURE.md's leftovers.
const MAX_FILE_LINES: usize = 750;

struct Violation {
    file: String,
    line: usize,
    rule: &'static str,
    text: String,
}

fn rust_files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// The code of a line without its `//` comment (string contents are kept: a rule word inside a
/// string literal is rare here and worth a look when it happens).
fn code_of(line: &str) -> &str {
    match line.find("//") {
        Some(i) => &line[..i],
        None => line,
    }
}

fn check(src: &Path, allowed_long: &[String]) -> Vec<Violation> {
    let mut found = Vec::new();
    for path in rust_files(src) {
        let rel = path
            .strip_prefix(src)
            .unwrap()
            .to_string_lossy()
            .replace('\\', "/");
        let text = std::fs::read_to_string(&path).unwrap();
        let in_db = rel.starts_with("db/");
        let in_dem = rel.starts_with("dem/");
        let in_cli = rel.starts_with("cli/");
        let mut push = |line: usize, rule: &'static str, t: &str| {
            found.push(Violation {
                file: rel.clone(),
                line,
                rule,
                text: t.trim().to_string(),
            })
        };
        // Inside the body of a kernel state type (Simulation, Particles, Clumps).
        let mut in_state_type = false;
        for (i, raw) in text.lines().enumerate() {
            let code = code_of(raw);
            if in_dem {
                let trimmed = code.trim_start();
                if ["Simulation", "Particles", "Clumps"]
                    .iter()
                    .any(|t| trimmed.starts_with(&format!("pub struct {t} {{")))
                {
                    in_state_type = true;
                } else if in_state_type && code.starts_with('}') {
                    in_state_type = false;
                } else if in_state_type && trimmed.starts_with("pub ") {
                    push(i + 1, "public field of a kernel state type", raw);
                }
            }
            if !in_db && code.contains("rusqlite") {
                push(i + 1, "rusqlite outside src/db", raw);
            }
            if in_dem {
                let mut rest = code;
                while let Some(at) = rest.find("crate::") {
                    let after = &rest[at + "crate::".len()..];
                    if !after.starts_with("dem") {
                        push(i + 1, "src/dem imports outside crate::dem", raw);
                    }
                    rest = after;
                }
            }
            if !in_cli {
                for mac in ["println!", "eprintln!", "print!", "eprint!", "dbg!"] {
                    let hit = code.match_indices(mac).any(|(at, _)| {
                        // `eprintln!` contains `println!`: only count whole macro names.
                        at == 0
                            || !code.as_bytes()[at - 1].is_ascii_alphanumeric()
                                && code.as_bytes()[at - 1] != b'_'
                    });
                    if hit {
                        push(i + 1, "printing outside src/cli", raw);
                    }
                }
                if code.contains("io::stdout()") || code.contains("io::stderr()") {
                    push(i + 1, "printing outside src/cli", raw);
                }
            }
        }
        let lines = text.lines().count();
        if lines > MAX_FILE_LINES && !allowed_long.contains(&rel) {
            push(
                lines,
                "file longer than the limit",
                &format!("{lines} lines"),
            );
        }
    }
    found
}

/// Files ARCHITECTURE.md lists as long on purpose: lines of its leftovers section of the form
/// "- `src/<path>` …" .
fn allowed_long_files(architecture: &str) -> Vec<String> {
    let Some(start) = architecture.find("## Deliberate leftovers") else {
        return Vec::new();
    };
    architecture[start..]
        .lines()
        .filter_map(|l| l.trim().strip_prefix("- `src/"))
        .filter_map(|l| l.split('`').next())
        .map(|s| s.to_string())
        .collect()
}

fn crate_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn source_tree_keeps_the_architecture_invariants() {
    let root = crate_root();
    let architecture = std::fs::read_to_string(root.join("ARCHITECTURE.md"))
        .expect("ARCHITECTURE.md at the crate root");
    let found = check(&root.join("src"), &allowed_long_files(&architecture));
    let report: Vec<String> = found
        .iter()
        .map(|v| format!("{}:{}: {}: {}", v.file, v.line, v.rule, v.text))
        .collect();
    assert!(report.is_empty(), "violations:\n{}", report.join("\n"));
}

#[test]
fn each_rule_fails_on_a_planted_violation() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path();
    for sub in ["db", "dem", "cli", "analysis"] {
        std::fs::create_dir_all(src.join(sub)).unwrap();
    }
    // Allowed: each rule's own home, comments, and the longer macro names.
    std::fs::write(
        src.join("db/mod.rs"),
        "use rusqlite::Connection;\nfn f() { let _ = 1; }\n",
    )
    .unwrap();
    std::fs::write(
        src.join("cli/mod.rs"),
        "fn f() { println!(\"hi\"); eprintln!(\"e\"); }\n",
    )
    .unwrap();
    std::fs::write(
        src.join("dem/ok.rs"),
        "use crate::dem::vec3::Vec3; // not crate::db\n",
    )
    .unwrap();
    assert!(check(src, &[]).is_empty(), "clean tree must pass");

    std::fs::write(
        src.join("analysis/bad_sql.rs"),
        "fn f(v: rusqlite::types::Value) {}\n",
    )
    .unwrap();
    std::fs::write(src.join("dem/bad_import.rs"), "use crate::sweep::Sweep;\n").unwrap();
    std::fs::write(
        src.join("dem/bad_fields.rs"),
        "pub struct Particles {\n    pub position: Vec<f64>,\n    pub(in crate::dem) mass: Vec<f64>,\n}\npub struct Other {\n    pub x: f64,\n}\n",
    )
    .unwrap();
    std::fs::write(
        src.join("analysis/bad_print.rs"),
        "fn f() { eprintln!(\"x\"); }\nfn g() { println!(\"y\"); }\n",
    )
    .unwrap();
    std::fs::write(
        src.join("analysis/long.rs"),
        "\n".repeat(MAX_FILE_LINES + 1),
    )
    .unwrap();
    let found = check(src, &[]);
    let rules = |file: &str| -> Vec<&str> {
        found
            .iter()
            .filter(|v| v.file == file)
            .map(|v| v.rule)
            .collect()
    };
    assert_eq!(rules("analysis/bad_sql.rs"), ["rusqlite outside src/db"]);
    assert_eq!(
        rules("dem/bad_import.rs"),
        ["src/dem imports outside crate::dem"]
    );
    assert_eq!(
        rules("dem/bad_fields.rs"),
        ["public field of a kernel state type"]
    );
    assert_eq!(
        rules("analysis/bad_print.rs"),
        ["printing outside src/cli", "printing outside src/cli"]
    );
    assert_eq!(rules("analysis/long.rs"), ["file longer than the limit"]);
    // ... and a listed leftover is allowed.
    let listed = check(src, &["analysis/long.rs".to_string()]);
    assert!(listed.iter().all(|v| v.file != "analysis/long.rs"));
}

#[test]
fn leftovers_are_read_from_architecture_md() {
    let text = "# A\n## Deliberate leftovers\n- `src/dem/big.rs` is long because …\n- other\n";
    assert_eq!(allowed_long_files(text), ["dem/big.rs"]);
}
