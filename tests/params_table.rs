//! The parameter table is the one source of truth: the scene conversions follow it both ways,
//! stored parameter sets lacking a newer key read as the value that reproduces the old
//! behaviour, and a key added from now on cannot change an existing job or bed key.

use kphi::dem::scene::{preset, PRESET_NAMES};
use kphi::sweep::params::{
    params_from_json, params_from_scene, scene_from_params, Home, InIdentity, Value, PARAMS,
};
use kphi::sweep::{bed_identity, canonical_identity};

/// The keys of the table as the identity rules found it (session of 2026-12-19). A key added
/// after it must carry the value that reproduces the behaviour from before it (`since`) and be
/// left out of every identity at that value; the keys here keep their place in the canonical
/// JSON as they are.
const KEYS_BEFORE_THE_RULE: [&str; 43] = [
    "grain.diameter",
    "grain.density",
    "grain.shear_modulus",
    "grain.poisson_ratio",
    "grain.restitution",
    "grain.shape",
    "grain.size_distribution.kind",
    "grain.size_distribution.sd",
    "grain.size_distribution.min",
    "grain.size_distribution.max",
    "grain.size_distribution.diameters",
    "grain.size_distribution.fractions",
    "friction.grain_grain",
    "friction.grain_intruder",
    "friction.grain_wall",
    "friction.rolling",
    "friction.rolling_wall",
    "friction.rolling_model",
    "container.diameter",
    "container.height",
    "bed.height",
    "intruder.diameter",
    "intruder.length",
    "intruder.speed",
    "penetration.target_depth",
    "penetration.fdr_interval",
    "numerics.dt_fraction",
    "numerics.penetration_dt_fraction",
    "numerics.allow_unsafe_dt",
    "numerics.skin_fraction",
    "preparation.protocol",
    "preparation.immersion",
    "preparation.settle_energy_ratio",
    "preparation.packing_fraction",
    "preparation.settle_time_cap",
    "test",
    "triaxial.grains",
    "triaxial.confining_stress",
    "triaxial.inertial_number",
    "triaxial.final_strain",
    "triaxial.preparation_friction",
    "triaxial.size_spread",
    "seed",
];

#[test]
fn every_preset_survives_the_round_trip_through_the_table() {
    for name in PRESET_NAMES.iter().chain(&["crash"]) {
        let scene = preset(name).unwrap();
        let params = params_from_scene(&scene);
        assert_eq!(params.len(), PARAMS.len(), "{name}: one value per key");
        assert_eq!(scene_from_params(&params), scene, "{name}");
    }
    // Every scene key is read back from the parameters, not from the stand-in scene.
    let base = preset("quick").unwrap();
    for spec in PARAMS {
        if let Home::Scene { get, .. } = spec.home {
            let mut params = params_from_scene(&base);
            let changed = match get(&base) {
                Value::Number(x) => Value::Number(if x == 0.0 { 0.25 } else { x * 1.25 }),
                Value::Integer(i) => Value::Integer(i + 7),
                Value::Text(t) => match spec.kind {
                    kphi::sweep::params::Kind::Choice(options) => {
                        Value::Text(options.iter().find(|o| **o != t).unwrap().to_string())
                    }
                    _ => continue,
                },
            };
            params.insert(spec.key, changed.clone());
            let scene = scene_from_params(&params);
            assert_eq!(
                get(&scene),
                changed,
                "{} is not set from the table",
                spec.key
            );
        }
    }
}

#[test]
fn keys_added_after_the_rule_change_no_stored_key() {
    let params = params_from_scene(&preset("quick").unwrap());
    let mut checked = 0;
    for spec in PARAMS {
        // The keys before the rule that are always hashed stay as they are; every other key
        // (the two numerics keys that already follow the rule, and any new one) is checked.
        let grandfathered =
            KEYS_BEFORE_THE_RULE.contains(&spec.key) && matches!(spec.identity, InIdentity::Always);
        if grandfathered {
            continue;
        }
        checked += 1;
        let since = spec.since.unwrap_or_else(|| {
            panic!(
                "{}: a new key needs the value that reproduces the behaviour from before it",
                spec.key
            )
        });
        let mut at_since = params.clone();
        at_since.insert(spec.key, since.value());
        let omitted = match spec.identity {
            InIdentity::Always => false,
            InIdentity::Never => true,
            InIdentity::OmittedWhen(rule) => rule(&at_since),
        };
        assert!(
            omitted,
            "{}: at its `since` value it must not enter a key",
            spec.key
        );
        let mut without = at_since.clone();
        without.remove(spec.key);
        assert_eq!(canonical_identity(&at_since), canonical_identity(&without));
        assert_eq!(bed_identity(&at_since), bed_identity(&without));
    }
    assert!(
        checked >= 2,
        "numerics.penetration_dt_fraction and allow_unsafe_dt are checked"
    );
    for key in KEYS_BEFORE_THE_RULE {
        assert!(
            PARAMS.iter().any(|s| s.key == key),
            "{key} left the table: stored jobs name it"
        );
    }
}

#[test]
fn a_stored_set_without_the_newer_keys_reads_as_their_since_values() {
    let params = params_from_scene(&preset("smoke").unwrap());
    let (key, json) = canonical_identity(&params);
    // The canonical JSON leaves out keys at their `since` value where the rule says so; reading
    // it back restores them.
    let restored = params_from_json(&json).unwrap();
    assert_eq!(restored, params);
    assert_eq!(canonical_identity(&restored).0, key);
    // A JSON from before the size distribution existed (its keys removed) reads as mono.
    let mut root: serde_json::Value = serde_json::from_str(&json).unwrap();
    let object = root["params"].as_object_mut().unwrap();
    object.retain(|k, _| !k.starts_with("grain.size_distribution."));
    let old = params_from_json(&root.to_string()).unwrap();
    assert_eq!(old, params);
}
