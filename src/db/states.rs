//! Typed values of the schema's text columns (job kind, job state, attempt outcome), the job
//! key, and the database's own cell type for answers to user queries.
//!
//! Each enum maps to the exact strings the migrations' CHECK constraints allow, so a value the
//! schema would refuse cannot be built, and a stored string this build does not know is an
//! error on read, never a silent default.

use rusqlite::types::{FromSql, FromSqlError, FromSqlResult, ToSql, ToSqlOutput, ValueRef};

macro_rules! text_enum {
    ($(#[$meta:meta])* $name:ident { $($variant:ident = $text:literal),+ $(,)? }) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name { $($variant),+ }

        impl $name {
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The string stored in the database.
            pub fn as_str(self) -> &'static str {
                match self { $($name::$variant => $text),+ }
            }

            pub fn parse(text: &str) -> Option<$name> {
                match text { $($text => Some($name::$variant),)+ _ => None }
            }
        }

        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl PartialEq<&str> for $name {
            fn eq(&self, other: &&str) -> bool {
                self.as_str() == *other
            }
        }

        impl ToSql for $name {
            fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
                Ok(ToSqlOutput::from(self.as_str()))
            }
        }

        impl FromSql for $name {
            fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
                let text = value.as_str()?;
                $name::parse(text).ok_or_else(|| {
                    FromSqlError::Other(
                        format!(concat!("unknown ", stringify!($name), " {:?}"), text).into(),
                    )
                })
            }
        }
    };
}

text_enum!(
    /// What a job row is: a penetration run, the preparation of a bed that runs share, or a
    /// triaxial element test of a material.
    JobKind { Penetration = "penetration", Bed = "bed", Triaxial = "triaxial" }
);

text_enum!(
    /// Where a job is in its life cycle (`jobs.state`).
    JobState {
        Queued = "queued",
        Running = "running",
        Done = "done",
        Failed = "failed",
        Cancelled = "cancelled",
    }
);

text_enum!(
    /// How one attempt ended (`attempts.outcome`); `Running` while it is still under way.
    Outcome {
        Running = "running",
        Done = "done",
        Failed = "failed",
        Lost = "lost",
        Interrupted = "interrupted",
    }
);

/// A job's identity: the hex BLAKE3 hash of its canonical parameters.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct JobKey(pub String);

impl JobKey {
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::ops::Deref for JobKey {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for JobKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<String> for JobKey {
    fn from(s: String) -> JobKey {
        JobKey(s)
    }
}

impl From<&str> for JobKey {
    fn from(s: &str) -> JobKey {
        JobKey(s.to_string())
    }
}

impl PartialEq<str> for JobKey {
    fn eq(&self, other: &str) -> bool {
        self.0 == other
    }
}

impl PartialEq<&str> for JobKey {
    fn eq(&self, other: &&str) -> bool {
        self.0 == *other
    }
}

impl PartialEq<String> for JobKey {
    fn eq(&self, other: &String) -> bool {
        &self.0 == other
    }
}

impl ToSql for JobKey {
    fn to_sql(&self) -> rusqlite::Result<ToSqlOutput<'_>> {
        Ok(ToSqlOutput::from(self.0.as_str()))
    }
}

impl FromSql for JobKey {
    fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
        Ok(JobKey(value.as_str()?.to_string()))
    }
}

/// One cell of a query answer, independent of the SQLite binding.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Null,
    Integer(i64),
    Real(f64),
    Text(String),
    Blob(Vec<u8>),
}

impl Cell {
    /// The cell as a number (integers widen), if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Cell::Real(x) => Some(*x),
            Cell::Integer(i) => Some(*i as f64),
            _ => None,
        }
    }

    /// The cell as text the way a user expects to read it (NULL as empty).
    pub fn to_text(&self) -> String {
        match self {
            Cell::Null => String::new(),
            Cell::Integer(i) => i.to_string(),
            Cell::Real(x) => x.to_string(),
            Cell::Text(t) => t.clone(),
            Cell::Blob(b) => format!("<{} bytes>", b.len()),
        }
    }
}

impl FromSql for Cell {
    fn column_result(value: ValueRef<'_>) -> FromSqlResult<Self> {
        Ok(match value {
            ValueRef::Null => Cell::Null,
            ValueRef::Integer(i) => Cell::Integer(i),
            ValueRef::Real(x) => Cell::Real(x),
            ValueRef::Text(t) => Cell::Text(String::from_utf8_lossy(t).into_owned()),
            ValueRef::Blob(b) => Cell::Blob(b.to_vec()),
        })
    }
}

/// What the scheduler knows of the process behind a lease owner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Liveness {
    /// The process runs (or may: another host, an unreadable owner): only its heartbeat counts.
    Unknown,
    /// The process is gone (this host, same boot, no such pid or another process under it).
    Dead,
}
