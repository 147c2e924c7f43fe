//! Job and bed identity: the canonical JSON of resolved parameters, its BLAKE3 key, the bed's
//! parameter subset, and replica seeds.

use super::params::{BedRole, InIdentity, ParamSpec, Params, ReadBy, Value};

/// What an identity names; a bed's canonical JSON carries `"kind": "bed"` first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Subject {
    Job,
    Bed,
}

/// The one identity function: sorted-key JSON of the SI values plus the kernel model version
/// (and the subject's kind for beds), hashed with blake3 (first 16 bytes, hex). The JSON's field
/// order is part of the key, so it is built in one place.
fn identity(subject: Subject, params: &Params) -> (String, String) {
    let mut map = serde_json::Map::new();
    for (k, v) in params {
        map.insert((*k).to_string(), v.to_json());
    }
    let mut root = serde_json::Map::new();
    if subject == Subject::Bed {
        root.insert("kind".into(), serde_json::Value::String("bed".into()));
    }
    root.insert(
        "model_version".into(),
        serde_json::Value::String(crate::dem::MODEL_VERSION.into()),
    );
    root.insert("params".into(), serde_json::Value::Object(map));
    let json = serde_json::to_string(&serde_json::Value::Object(root)).expect("json");
    (hex(&blake3::hash(json.as_bytes()).as_bytes()[..16]), json)
}

fn spec_of(key: &str) -> &'static ParamSpec {
    super::params::spec(key).expect("a resolved parameter set holds only the table's keys")
}

/// Whether the identity leaves `key` out at its value in `params` (see [`InIdentity`]).
fn omitted_at_default(params: &Params, key: &str) -> bool {
    match spec_of(key).identity {
        InIdentity::Always => false,
        InIdentity::Never => true,
        InIdentity::OmittedWhen(omitted) => omitted(params),
    }
}

/// The parameters a job's identity hashes: those its kind reads ([`ReadBy`]). A penetration
/// job leaves out `test` and every `triaxial.*` key (so adding them changed no existing key); an
/// element test keeps only its material, `test`, `triaxial.*`, the time step and the seed —
/// nothing of the container, intruder or bed preparation.
fn identity_params(params: &Params) -> Params {
    let triaxial = super::params::is_triaxial(params);
    params
        .iter()
        .filter(|(k, _)| !omitted_at_default(params, k))
        .filter(|(k, _)| {
            let read_by = spec_of(k).read_by;
            if triaxial {
                read_by != ReadBy::Penetration
            } else {
                read_by != ReadBy::Element
            }
        })
        .map(|(k, v)| (*k, v.clone()))
        .collect()
}

/// Canonical identity of a job's parameter set (see [`identity`]).
pub fn canonical_identity(params: &Params) -> (String, String) {
    identity(Subject::Job, &identity_params(params))
}

/// The material key: the hash of the material's keys (plus the model version), shared by the
/// element tests and penetration runs of the same grains, so one element test serves every
/// penetration point of its material.
pub fn material_identity(params: &Params) -> (String, String) {
    let material: Params = params
        .iter()
        .filter(|(k, _)| spec_of(k).material)
        .map(|(k, v)| (*k, v.clone()))
        .collect();
    identity(Subject::Job, &material)
}

/// Identity of a *parameter point*: the job identity without the seed, so the replicas of one
/// point share it (the key pooled φ readings are stored under).
pub fn point_identity(params: &Params) -> (String, String) {
    let without_seed: Params = params
        .iter()
        .filter(|(k, _)| **k != "seed")
        .map(|(k, v)| (*k, v.clone()))
        .collect();
    canonical_identity(&without_seed)
}

/// The parameters that shape a job's bed ([`BedRole`]): jobs that differ only in the others
/// share one bed. A key at the value that reproduces the behaviour from before it existed is
/// left out, as from a job's identity.
pub fn bed_params(params: &Params) -> Params {
    let insert =
        matches!(params.get("preparation.protocol"), Some(Value::Text(p)) if p == "insert");
    params
        .iter()
        .filter(|(k, _)| !omitted_at_default(params, k))
        .filter(|(k, _)| match spec_of(k).bed {
            BedRole::Shapes => true,
            BedRole::Not => false,
            BedRole::WithIntruderStanding => !insert,
        })
        .map(|(k, v)| (*k, v.clone()))
        .collect()
}

/// Identity of a prepared bed: like a job's, over [`bed_params`], marked `"kind": "bed"`.
pub fn bed_identity(params: &Params) -> (String, String) {
    identity(Subject::Bed, &bed_params(params))
}

pub(super) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Seed of replica `r` of a point whose seed is `base`: replica 0 keeps `base`; replica r ≥ 1
/// takes the first 8 bytes (little endian) of blake3(base ‖ r), both as u64 little endian.
pub fn replica_seed(base: u64, replica: u32) -> u64 {
    if replica == 0 {
        return base;
    }
    let mut input = [0u8; 16];
    input[..8].copy_from_slice(&base.to_le_bytes());
    input[8..].copy_from_slice(&(replica as u64).to_le_bytes());
    let hash = blake3::hash(&input);
    u64::from_le_bytes(hash.as_bytes()[..8].try_into().unwrap())
}
