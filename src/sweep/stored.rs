//! Reading a stored parameter set back from its canonical JSON: a job's, a bed's (which leaves
//! out what does not shape the bed) and an element test's (which leaves out the scene), with the
//! values that reproduce old behaviour for keys added after the job was stored.

use super::params::{params_from_scene, Home, Kind, Params, Value, PARAMS};

/// Stand-ins for the keys a bed's JSON leaves out (`sweep::bed_params`): they do not influence
/// the preparation, only what comes after it, and a job replaces them with its own.
const BED_PLACEHOLDERS: [(&str, f64); 7] = [
    ("intruder.speed", 0.02),
    ("penetration.target_depth", 0.01),
    ("penetration.fdr_interval", 1e-4),
    ("intruder.diameter", 0.01),
    ("intruder.length", 0.05),
    ("friction.grain_intruder", 0.3),
    ("preparation.immersion", 2.5),
];

/// Like [`params_from_json`] for a bed's JSON, filling the keys that do not shape a bed.
pub fn bed_params_from_json(json: &str) -> Result<Params, String> {
    let mut root: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format!("bed parameters are not JSON: {e}"))?;
    let object = root
        .get_mut("params")
        .and_then(|p| p.as_object_mut())
        .ok_or("bed parameters lack a 'params' object")?;
    for (k, v) in BED_PLACEHOLDERS {
        object.entry(k.to_string()).or_insert(serde_json::json!(v));
    }
    params_from_json(&root.to_string())
}

/// Stand-ins for the scene keys an element test's JSON leaves out (the `reduced` preset's).
fn scene_stand_in(key: &str) -> Option<serde_json::Value> {
    let scene = crate::dem::scene::preset("reduced")?;
    params_from_scene(&scene).get(key).map(|v| v.to_json())
}

/// Reads a resolved parameter set back from its canonical JSON (`{"model_version", "params"}`).
pub fn params_from_json(json: &str) -> Result<Params, String> {
    let root: serde_json::Value =
        serde_json::from_str(json).map_err(|e| format!("parameters are not JSON: {e}"))?;
    let object = root
        .get("params")
        .and_then(|p| p.as_object())
        .ok_or("parameters lack a 'params' object")?;
    let mut params = Params::new();
    let is_triaxial_json = object.get("test").and_then(|t| t.as_str()) == Some("triaxial");
    // Keys added after a job was stored take the value that reproduces the old behaviour; an
    // element test's JSON leaves out the scene's keys, and any stand-in serves, as nothing of an
    // element test reads them.
    let legacy = |spec: &super::params::ParamSpec| -> Option<serde_json::Value> {
        match (spec.since, spec.home) {
            (Some(value), _) => Some(value.value().to_json()),
            (None, Home::Scene { .. } | Home::SizeDistribution { .. }) if is_triaxial_json => {
                scene_stand_in(spec.key)
            }
            _ => None,
        }
    };
    for spec in PARAMS {
        let fallback = legacy(spec);
        let value = object
            .get(spec.key)
            .or(fallback.as_ref())
            .ok_or_else(|| format!("parameter {} missing", spec.key))?;
        let v = match spec.kind {
            Kind::Number { .. } => Value::Number(
                value
                    .as_f64()
                    .ok_or_else(|| format!("parameter {} is not a number", spec.key))?,
            ),
            Kind::Integer { .. } => Value::Integer(
                value
                    .as_u64()
                    .ok_or_else(|| format!("parameter {} is not an integer", spec.key))?,
            ),
            Kind::Choice(_) | Kind::List { .. } => Value::Text(
                value
                    .as_str()
                    .ok_or_else(|| format!("parameter {} is not a string", spec.key))?
                    .to_string(),
            ),
        };
        params.insert(spec.key, v);
    }
    Ok(params)
}
