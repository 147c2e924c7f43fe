//! Names the user types or reads: job keys resolved from a prefix, study names made file names.

use crate::db::Db;

/// One job key from a prefix the user typed: 1–32 lowercase hexadecimal digits matching exactly
/// one stored key. Anything else is a message for the user (exit 2), never a wildcard.
pub(super) fn resolve_key(db: &Db, prefix: &str) -> anyhow::Result<Result<String, String>> {
    if prefix.is_empty()
        || prefix.len() > 32
        || !prefix
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    {
        return Ok(Err(format!(
            "job key {prefix:?}: a key or key prefix is 1 to 32 lowercase hexadecimal digits"
        )));
    }
    let matches = db.keys_with_prefix(prefix, 6)?;
    Ok(match matches.as_slice() {
        [] => Err(format!("no job key starts with {prefix:?}")),
        [one] => Ok(one.clone()),
        many => Err(format!(
            "job key prefix {prefix:?} is ambiguous: {}{}",
            many.iter()
                .take(5)
                .map(|k| &k[..12.min(k.len())])
                .collect::<Vec<_>>()
                .join(", "),
            if many.len() > 5 { ", …" } else { "" }
        )),
    })
}

/// A study name made safe for a file name: letters, digits and `-` kept, the rest `_`.
pub(super) fn file_stem_of(study: &str) -> String {
    study
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}
