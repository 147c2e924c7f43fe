//! `numerics.on_blowup = "halve-dt"`: a penetration that blows up (here e = 0.05 at 0.5 T_R,
//! dt·ω ≈ 1.9 against a damped Verlet bound of 1.10) fails, and a derived job at half the
//! penetration step — its own key, the key a sweep asking for that step directly gets — takes
//! its place in the same study, on the same bed, flagged in `fig7_points`. Without the policy
//! the job only fails.

mod slurm_support;
use slurm_support::*;

fn sweep(dir: &std::path::Path, name: &str, step: &str, policy: &str) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        format!(
            "name = \"{name}\"\n[base]\npreset = \"crash\"\nseed = 1\ngrain.restitution = 0.05\nnumerics.allow_unsafe_dt = true\nnumerics.penetration_dt_fraction = {step}\n{policy}"
        ),
    )
    .unwrap();
    path
}

#[test]
fn a_blow_up_under_halve_dt_is_run_again_at_half_the_step() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("d.sqlite");
    let plain = sweep(dir.path(), "plain", "0.5", "");
    let out = kphi(&db, &["run", plain.to_str().unwrap()], &[]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert_eq!(
        query(
            &db,
            "SELECT count(*) FROM jobs WHERE derived_from IS NOT NULL"
        ),
        "count(*)\n0\n"
    );

    let halving = sweep(
        dir.path(),
        "halving",
        "0.5",
        "numerics.on_blowup = \"halve-dt\"\n",
    );
    let out = kphi(&db, &["run", halving.to_str().unwrap()], &[]);
    // The parent is the plain campaign's failed job: the policy is set on it, and it is retried.
    let out = if query(&db, "SELECT count(*) FROM jobs WHERE state = 'failed'") == "count(*)\n1\n" {
        let r = kphi(&db, &["retry", "--failed", "--campaign", "halving"], &[]);
        assert!(r.status.success(), "{}", text(&r));
        kphi(&db, &["run", "--campaign", "halving"], &[])
    } else {
        out
    };
    assert_eq!(
        out.status.code(),
        Some(1),
        "the parent fails: {}",
        text(&out)
    );
    let derived = query(
        &db,
        "SELECT d.bed_key = p.bed_key, json_extract(d.params_json, '$.params.\"numerics.penetration_dt_fraction\"'),
                d.derived_reason LIKE 'halve-dt: penetration step 0.5 → 0.25 T_R after a blow-up (%'
         FROM jobs d JOIN jobs p ON p.job_key = d.derived_from WHERE p.derived_from IS NULL",
    );
    let row: Vec<&str> = derived
        .lines()
        .nth(1)
        .expect("a derived job")
        .split(',')
        .collect();
    assert_eq!(
        row,
        ["1", "0.25", "1"],
        "same bed, half the step, the reason: {derived}"
    );
    // It stands in for its parent in the study and says so.
    let points = query(
        &db,
        "SELECT count(*) FROM fig7_points WHERE campaign = 'halving' AND derived_from IS NOT NULL",
    );
    assert_eq!(points, "count(*)\n1\n", "{}", text(&out));
    // Its key is the one a sweep at 0.25 gets: submitting that adds no job.
    let direct = sweep(dir.path(), "direct", "0.25", "");
    let out = kphi(&db, &["submit", direct.to_str().unwrap()], &[]);
    assert!(text(&out).contains("0 new jobs"), "{}", text(&out));
}
