//! The codecs of before serde still read what the last build before them wrote
//! (`tests/data/codecs/`, see its README): checkpoints of format 3 load with the same state bits
//! and continue the same trajectory; re-saved as format 4 they give the same state and the same
//! continuation; the field frame `kphiCG01` and the co-moving blob `kphiCM02` decode to what
//! today's codecs round-trip bit for bit.

use kphi::analysis::comoving::{decode_configurations, encode_configurations};
use kphi::analysis::field_frame::FieldFrame;
use kphi::dem::checkpoint::{self, FORMAT_VERSION};
use kphi::dem::penetration::{RunControl, SceneRun};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/codecs")
        .join(name)
}

/// blake3 over the state bits the fixture README names, plus the counters.
fn digest(run: &SceneRun) -> String {
    let mut h = blake3::Hasher::new();
    let p = run.sim.particles();
    for v in p
        .position()
        .iter()
        .chain(p.velocity())
        .chain(p.angular_velocity())
        .chain(&run.sim.neighbours().history)
    {
        for x in v {
            h.update(&x.to_bits().to_le_bytes());
        }
    }
    for x in p.radius().iter().chain(p.mass()) {
        h.update(&x.to_bits().to_le_bytes());
    }
    if let Some(c) = run.sim.clumps() {
        for q in c.orientation() {
            for x in [q.w, q.x, q.y, q.z] {
                h.update(&x.to_bits().to_le_bytes());
            }
        }
        for v in c.momentum().iter().chain(c.position()) {
            for x in v {
                h.update(&x.to_bits().to_le_bytes());
            }
        }
    }
    format!(
        "{} steps={} grains={} frames={} fdr={} phase={:?}",
        &h.finalize().to_hex()[..32],
        run.sim.step_count(),
        p.position().len(),
        run.field_frames.len(),
        run.fdr.len(),
        run.phase
    )
}

fn continue_500_steps(run: &mut SceneRun) {
    let cancel = AtomicBool::new(false);
    let threads = AtomicUsize::new(1);
    let mut progress = |_: &kphi::dem::penetration::Progress| {};
    let mut control = RunControl::new(&cancel, &threads, &mut progress);
    control.stop_after_steps = Some(500);
    run.run(&mut control).unwrap();
}

const CASES: [(&str, &str, &str); 2] = [
    (
        "sphere-run-format3.ckpt",
        "99319eaaaf6951854bbe814702b22e15 steps=20000 grains=838 frames=3 fdr=9 phase=Penetrate",
        "6ca327bac06f930437bee63dc84c26d1 steps=20500 grains=838 frames=3 fdr=12 phase=Penetrate",
    ),
    (
        "dimer-run-format3.ckpt",
        "27452657bb7baea9b42f95868c0490b2 steps=3000 grains=416 frames=0 fdr=0 phase=Pour",
        "c81017d0ff21e15be2615098d7bf6bb6 steps=3500 grains=416 frames=0 fdr=0 phase=Pour",
    ),
];

#[test]
fn format_3_checkpoints_load_and_continue_as_the_build_that_wrote_them() {
    for (name, state, after) in CASES {
        let mut run = SceneRun::load(&fixture(name)).unwrap();
        assert_eq!(digest(&run), state, "{name} as read");
        continue_500_steps(&mut run);
        assert_eq!(digest(&run), after, "{name} after 500 steps");
    }
}

#[test]
fn a_format_3_run_resaved_in_the_current_format_is_the_same_run() {
    let dir = tempfile::tempdir().unwrap();
    for (name, state, after) in CASES {
        let old = SceneRun::load(&fixture(name)).unwrap();
        let path = dir.path().join(name);
        old.save(&path).unwrap();
        let (_, _, format) = checkpoint::read_file(&path, kphi::dem::MODEL_VERSION).unwrap();
        assert_eq!(format, FORMAT_VERSION);
        let mut new = SceneRun::load(&path).unwrap();
        assert_eq!(new.sim.encode_state(), old.sim.encode_state(), "{name}");
        assert_eq!(new.scene, old.scene);
        assert_eq!(new.bed, old.bed);
        assert_eq!(new.field_frames, old.field_frames);
        assert_eq!(digest(&new), state);
        continue_500_steps(&mut new);
        assert_eq!(
            digest(&new),
            after,
            "{name} after 500 steps from the current format"
        );
    }
}

#[test]
fn a_flipped_payload_byte_or_an_unknown_enum_index_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let run = SceneRun::load(&fixture("sphere-run-format3.ckpt")).unwrap();
    let path = dir.path().join("run.ckpt");
    run.save(&path).unwrap();
    let (kind, payload, _) = checkpoint::read_file(&path, kphi::dem::MODEL_VERSION).unwrap();
    // Where the encoder put the phase: the one byte that differs from the same run at another
    // phase. An index past the last variant there must be refused.
    let mut other = SceneRun::load(&fixture("sphere-run-format3.ckpt")).unwrap();
    other.phase = kphi::dem::penetration::Phase::Done;
    other.save(&path).unwrap();
    let (_, other_payload, _) = checkpoint::read_file(&path, kphi::dem::MODEL_VERSION).unwrap();
    let differing: Vec<usize> = (0..payload.len())
        .filter(|&i| payload[i] != other_payload[i])
        .collect();
    assert_eq!(differing.len(), 1, "the phase is one byte");
    let mut bad = payload.clone();
    bad[differing[0]] = 9;
    let bytes = checkpoint::framed(FORMAT_VERSION, &kind, kphi::dem::MODEL_VERSION, &bad);
    std::fs::write(&path, bytes).unwrap();
    let error = SceneRun::load(&path)
        .err()
        .expect("an unknown phase index is an error");
    assert!(error.to_string().contains("does not decode"), "{error}");
    // A truncated payload (checksum recomputed) is an error too, not a short run.
    let bytes = checkpoint::framed(
        FORMAT_VERSION,
        &kind,
        kphi::dem::MODEL_VERSION,
        &payload[..payload.len() - 3],
    );
    std::fs::write(&path, bytes).unwrap();
    assert!(SceneRun::load(&path).is_err());
}

#[test]
fn the_field_frame_of_format_cg01_decodes_and_round_trips_in_cg02() {
    let old = std::fs::read(fixture("field-frame-cg01.bin")).unwrap();
    assert_eq!(&old[..8], b"kphiCG01");
    let frame = FieldFrame::decode(&old).unwrap();
    assert!(!frame.fields.is_empty() && frame.geometry.grain_diameter > 0.0);
    let new = frame.encode();
    assert_eq!(&new[..8], b"kphiCG02");
    let again = FieldFrame::decode(&new).unwrap();
    let bits = |f: &FieldFrame| -> Vec<u64> {
        f.fields
            .iter()
            .flat_map(|g| g.cells.iter())
            .flat_map(|c| {
                c.stress
                    .iter()
                    .chain(&c.velocity)
                    .chain([&c.density, &c.contacts])
            })
            .map(|x| x.to_bits())
            .collect()
    };
    assert_eq!(bits(&again), bits(&frame));
    assert_eq!(again.geometry, frame.geometry);
    // The frame stored in the format-3 checkpoint is the same bytes as the fixture.
    let run = SceneRun::load(&fixture("sphere-run-format3.ckpt")).unwrap();
    assert_eq!(run.field_frames[0], old);
}

#[test]
fn the_comoving_blob_of_format_cm02_decodes_and_round_trips_in_cm03() {
    let old = std::fs::read(fixture("comoving-cm02.bin")).unwrap();
    assert_eq!(&old[..8], b"kphiCM02");
    let configurations = decode_configurations(&old).unwrap();
    assert!(configurations[0].in_window && configurations[0].first_depth.is_finite());
    assert!(configurations.iter().skip(1).all(|c| !c.in_window));
    let new = encode_configurations(&configurations);
    assert_eq!(&new[..8], b"kphiCM03");
    let again = decode_configurations(&new).unwrap();
    assert_eq!(again, configurations);
}

/// postcard is not self-describing: a field added to, removed from or reordered in any struct
/// of a checkpoint changes the layout, and a file of the old layout would then fail to decode
/// (or worse, decode wrongly). This pins the layout of format 6 through a fresh run's payload
/// (its arrays are empty, so only the field structure and the preset's values are in it), and
/// that each newer format is the older layout followed by what it added (the energy books, one
/// byte when there are none; the settle criterion, one byte), so format 4's digest, pinned when
/// it was current, still holds for the prefix.
/// When it fails: bump `checkpoint::FORMAT_VERSION`, keep a reader for the old layout, and
/// update the digest.
#[test]
fn the_layout_of_format_6_is_pinned_and_extends_formats_4_and_5() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fresh.ckpt");
    let mut fresh = SceneRun::new(kphi::dem::scene::preset("crash").unwrap());
    // A limit this build chooses, not part of the layout: held at the value the digest saw.
    fresh.sim.numerics_mut().max_overlap_fraction = 0.5;
    fresh.scene.settle_energy = kphi::dem::scene::SettleEnergy::Translational;
    fresh.save(&path).unwrap();
    let (kind, payload, format) = checkpoint::read_file(&path, kphi::dem::MODEL_VERSION).unwrap();
    assert_eq!(format, 6, "the digest below is format 6's");
    let digest = |bytes: &[u8]| blake3::hash(bytes).to_hex()[..16].to_string();
    assert_eq!(
        (payload.len(), digest(&payload).as_str()),
        (1044, "eb0912c2008c24e2"),
        "checkpoint layout changed: bump FORMAT_VERSION (see this test's comment)"
    );
    assert_eq!(payload[1043], 1, "the settle criterion is the last byte");
    let format_4 = &payload[..1042];
    assert_eq!(
        digest(format_4).as_str(),
        "27149c874d3623e3",
        "format 4's layout is no longer the prefix"
    );
    // Files of formats 4 and 5 of the same run load as the same run, without books and with the
    // total-energy settle criterion (the only one before format 6).
    for (old_format, bytes) in [(4, format_4), (5, &payload[..1043])] {
        let old = dir.path().join(format!("format{old_format}.ckpt"));
        std::fs::write(
            &old,
            checkpoint::framed(old_format, &kind, kphi::dem::MODEL_VERSION, bytes),
        )
        .unwrap();
        let mut loaded = SceneRun::load(&old).unwrap();
        // Loading applies this build's overlap limit; the state is otherwise the file's.
        loaded.sim.numerics_mut().max_overlap_fraction = 0.5;
        assert_eq!(loaded.sim.encode_state(), fresh.sim.encode_state());
        assert_eq!(
            loaded.scene.settle_energy,
            kphi::dem::scene::SettleEnergy::Total
        );
        loaded.scene.settle_energy = fresh.scene.settle_energy;
        assert_eq!(loaded.scene, fresh.scene);
        assert!(loaded.sim.energy_account().is_none());
    }
    let again = SceneRun::load(&path).unwrap();
    assert_eq!(again.scene, fresh.scene);
}

#[test]
fn the_energy_books_survive_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("books.ckpt");
    let mut run = SceneRun::load(&fixture("sphere-run-format3.ckpt")).unwrap();
    run.sim.start_energy_accounting();
    for _ in 0..50 {
        run.sim.step().unwrap();
    }
    run.save(&path).unwrap();
    let again = SceneRun::load(&path).unwrap();
    assert!(run.sim.energy_account().unwrap().start.is_some());
    assert_eq!(again.sim.energy_account(), run.sim.energy_account());
}
