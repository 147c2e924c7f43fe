//! `kphi plot fields` (and the other commands that take one job key) on good and bad input: a
//! finished job draws its averaged field; a pattern, an empty key, an unknown key, a bed's key
//! and an estimator the job does not have are clear errors (exit 2) that write nothing.

mod common;

use common::kphi_in as kphi;

#[test]
fn plot_fields_draws_a_job_and_refuses_bad_keys_and_estimators() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy("sweeps/smoke.toml", dir.path().join("smoke.toml")).unwrap();
    let (code, _, err) = kphi(dir.path(), &["run", "smoke.toml", "--workers", "1"]);
    assert_eq!(code, 0, "{err}");
    let db = dir.path().join("k.sqlite");
    let job = common::query_csv(&db, "SELECT job_key FROM jobs WHERE kind = 'penetration'");
    let job = job.lines().nth(1).unwrap().to_string();
    let bed = common::query_csv(&db, "SELECT job_key FROM jobs WHERE kind = 'bed'");
    let bed = bed.lines().nth(1).unwrap().to_string();

    let (code, _, err) = kphi(dir.path(), &["plot", "fields", &job[..8], "--out", "figs"]);
    assert_eq!(code, 0, "{err}");
    let drawn: Vec<_> = std::fs::read_dir(dir.path().join("figs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(drawn.iter().any(|f| f.ends_with(".svg")), "{drawn:?}");
    assert!(drawn.iter().any(|f| f.ends_with(".png")), "{drawn:?}");

    for (key, expected) in [
        ("%", "hexadecimal"),
        ("", "hexadecimal"),
        ("0000000000000000", "no job key starts with"),
        (&bed[..12], "no penetration job"),
    ] {
        for command in [
            vec!["plot", "fields", key, "--out", "bad"],
            vec!["export", "fields", key, "--out", "bad"],
            vec!["snapshot", key, "--depths", "2 mm", "--out", "bad"],
        ] {
            let (code, _, err) = kphi(dir.path(), &command);
            assert_eq!(code, 2, "{command:?}: {err}");
            assert!(
                err.contains(expected)
                    || (expected == "no penetration job" && err.contains("no job")),
                "{command:?}: {err}"
            );
        }
    }
    let (code, _, err) = kphi(
        dir.path(),
        &[
            "plot",
            "fields",
            &job,
            "--estimator",
            "gauss-w9.000d",
            "--out",
            "bad",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no co-moving field for estimator gauss-w9.000d"),
        "{err}"
    );
    assert!(!dir.path().join("bad").exists(), "an error wrote files");
}
