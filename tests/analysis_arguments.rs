//! Bad arguments to the analysis commands exit 2 with the flag and value named, and write
//! nothing: no database is created, no fit or setting is stored.

use std::process::Command;

fn kphi(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_kphi"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bad_analysis_arguments_exit_2_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("k.sqlite");
    let db = db.to_str().unwrap();
    for (args, expect) in [
        (
            vec![
                "--db",
                db,
                "analyse",
                "--campaign",
                "c",
                "--fit-window-hs",
                "2,1",
            ],
            "--fit-window-hs \"2,1\"",
        ),
        (
            vec!["--db", db, "analyse", "--fit-window-hs", "1,2"],
            "give --campaign",
        ),
        (
            vec!["--db", db, "analyse", "--fit-range", "x"],
            "--fit-range \"x\"",
        ),
        (
            vec!["--db", db, "analyse", "--campaign", "c"],
            "does not exist",
        ),
    ] {
        let out = kphi(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
        assert!(
            std::fs::read_dir(dir.path()).unwrap().next().is_none(),
            "{args:?}: nothing may be written"
        );
    }
}
