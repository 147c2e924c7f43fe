//! Checkpoint files: the whole kernel state, so a restarted run continues bitwise identically.
//!
//! Layout: magic `KPHICKPT`, format version (u32), kernel model version (string), kind
//! (string), payload length (u64), payload, blake3 of everything before (32 bytes). Files are
//! written to a temporary name, synced and renamed, so a crash leaves either the old or the new
//! checkpoint, never half of one.
//!
//! Since format 4 the payload is the serde form of the state in postcard, which writes every f64
//! as its 8 little-endian bytes (floats round-trip bit for bit) and every enum as its variant
//! index (an unknown index is an error, never a default). Formats 1–3 were written field by field
//! and are still read ([`legacy`]).

use super::boundaries::{Intruder, IntruderLoad, Wall};
use super::clumps::Clumps;
use super::neighbours::NeighbourList;
use super::params::{ContactParams, NumericsParams};
use super::particles::Particles;
use super::simulation::{Diagnostics, IntruderMotion, Simulation, MAX_WALLS};
use super::vec3::Vec3;
use legacy::StateReader;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::borrow::Cow;
use std::io::Write;
use std::path::Path;
use std::sync::OnceLock;

pub(crate) mod legacy;

const MAGIC: &[u8; 8] = b"KPHICKPT";
/// Version 2 added the clump section of the kernel state (and the scene's shape and size
/// distribution), version 3 the scene's penetration time step, version 4 moved the payload to
/// serde + postcard, version 5 appended the run's energy books to a run checkpoint (a kernel
/// state is laid out as in 4), version 6 the scene's settle criterion after them; versions 1–5
/// are still read.
pub const FORMAT_VERSION: u32 = 6;
const OLDEST_READABLE_FORMAT: u32 = 1;
/// The first format whose payload is postcard.
pub const FIRST_SERDE_FORMAT: u32 = 4;

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("checkpoint {path}: not a kphi checkpoint")]
    BadMagic { path: String },
    #[error("checkpoint {path}: checksum mismatch (file is damaged)")]
    Checksum { path: String },
    #[error("checkpoint {path}: format version {found}, this build reads {expected}")]
    Format {
        path: String,
        found: u32,
        expected: u32,
    },
    #[error("checkpoint {path}: written by kernel model {found}, this kernel is {expected}; it will not be resumed")]
    ModelVersion {
        path: String,
        found: String,
        expected: String,
    },
    #[error("checkpoint is truncated or malformed at byte {0}")]
    Malformed(usize),
    #[error("checkpoint payload does not decode: {0}")]
    Decode(String),
}

pub(crate) type R<T> = Result<T, CheckpointError>;

/// Where a checkpoint write is: before its temporary file is created, or after that file is
/// synced and before it is renamed into place.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriteStage {
    Write,
    Rename,
}

/// A fault injector for crash tests: called at each [`WriteStage`]; an error it returns is the
/// write's error (e.g. ENOSPC), and it may kill the process. The kernel imports nothing of the
/// application, so the application installs it (kphi's failpoints do, once, at start-up).
pub type WriteHook = fn(WriteStage) -> std::io::Result<()>;

static WRITE_HOOK: OnceLock<WriteHook> = OnceLock::new();

/// Installs the process-wide [`WriteHook`]; later calls are ignored.
pub fn install_write_hook(hook: WriteHook) {
    let _ = WRITE_HOOK.set(hook);
}

fn write_hook(stage: WriteStage) -> std::io::Result<()> {
    WRITE_HOOK.get().map_or(Ok(()), |hook| hook(stage))
}

/// True when an I/O error means the disk (or quota) is full: retrying cannot help until
/// space is freed, so a runner stops claiming work.
pub fn is_storage_full(error: &std::io::Error) -> bool {
    matches!(
        error.kind(),
        std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
    )
}

/// The bytes of a checkpoint file: header, payload and checksum (see the module text).
pub fn framed(format: u32, kind: &str, model_version: &str, payload: &[u8]) -> Vec<u8> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&format.to_le_bytes());
    for text in [model_version, kind] {
        bytes.extend_from_slice(&(text.len() as u64).to_le_bytes());
        bytes.extend_from_slice(text.as_bytes());
    }
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(payload);
    let checksum = blake3::hash(&bytes);
    bytes.extend_from_slice(checksum.as_bytes());
    bytes
}

/// Writes `payload` atomically with header and checksum.
pub fn write_file(path: &Path, kind: &str, model_version: &str, payload: &[u8]) -> R<()> {
    let io = |source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    };
    let bytes = framed(FORMAT_VERSION, kind, model_version, payload);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    let temporary = path.with_extension("tmp");
    write_hook(WriteStage::Write).map_err(io)?;
    {
        let mut file = std::fs::File::create(&temporary).map_err(io)?;
        file.write_all(&bytes).map_err(io)?;
        file.sync_all().map_err(io)?;
    }
    write_hook(WriteStage::Rename).map_err(io)?;
    std::fs::rename(&temporary, path).map_err(io)?;
    Ok(())
}

/// Reads a checkpoint, checking magic, checksum, format and model version; returns (kind,
/// payload, format version).
pub fn read_file(path: &Path, model_version: &str) -> R<(String, Vec<u8>, u32)> {
    let name = path.display().to_string();
    let data = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: name.clone(),
        source,
    })?;
    if data.len() < 8 + 32 || &data[..8] != MAGIC {
        return Err(CheckpointError::BadMagic { path: name });
    }
    let (body, checksum) = data.split_at(data.len() - 32);
    if blake3::hash(body).as_bytes() != checksum {
        return Err(CheckpointError::Checksum { path: name });
    }
    let mut r = StateReader::new(&body[8..], 0);
    let format = r.u32()?;
    if !(OLDEST_READABLE_FORMAT..=FORMAT_VERSION).contains(&format) {
        return Err(CheckpointError::Format {
            path: name,
            found: format,
            expected: FORMAT_VERSION,
        });
    }
    let found_model = r.str()?;
    if found_model != model_version {
        return Err(CheckpointError::ModelVersion {
            path: name,
            found: found_model,
            expected: model_version.to_string(),
        });
    }
    let kind = r.str()?;
    let n = r.len()?;
    Ok((kind, r.take(n)?.to_vec(), format))
}

/// The serde form of a payload (postcard).
pub fn encode<T: Serialize + ?Sized>(value: &T) -> Vec<u8> {
    postcard::to_stdvec(value).expect("postcard writes into memory without failing")
}

/// Reads [`encode`]'s output; trailing bytes are an error (the file is not one we wrote).
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> R<T> {
    let (value, rest) =
        postcard::take_from_bytes(bytes).map_err(|e| CheckpointError::Decode(e.to_string()))?;
    if !rest.is_empty() {
        return Err(CheckpointError::Decode(format!(
            "{} trailing bytes",
            rest.len()
        )));
    }
    Ok(value)
}

/// The complete kernel state in the order it is written (format 4). Borrowed when saving,
/// owned when loading, so one type describes both directions. Per-step work buffers (pair
/// outputs, overlaps) and caches rebuilt on load are not part of it.
#[derive(Serialize, Deserialize)]
pub(crate) struct KernelState<'a> {
    contact: Cow<'a, ContactParams>,
    numerics: Cow<'a, NumericsParams>,
    particles: Cow<'a, Particles>,
    walls: Cow<'a, [Wall]>,
    wall_history: Cow<'a, [Vec<Vec3>]>,
    intruder: Cow<'a, Option<Intruder>>,
    intruder_motion: Cow<'a, Option<IntruderMotion>>,
    intruder_history: Cow<'a, [Vec3]>,
    wall_totals: [Vec3; MAX_WALLS],
    neighbours: Cow<'a, NeighbourList>,
    step_count: u64,
    diagnostics: Cow<'a, Diagnostics>,
    energy_check: f64,
    intruder_load: IntruderLoad,
    clumps: Cow<'a, Option<Clumps>>,
}

impl Simulation {
    pub(crate) fn kernel_state(&self) -> KernelState<'_> {
        KernelState {
            contact: Cow::Borrowed(&self.contact),
            numerics: Cow::Borrowed(&self.numerics),
            particles: Cow::Borrowed(&self.particles),
            walls: Cow::Borrowed(&self.walls),
            wall_history: Cow::Borrowed(&self.wall_history),
            intruder: Cow::Borrowed(&self.intruder),
            intruder_motion: Cow::Borrowed(&self.intruder_motion),
            intruder_history: Cow::Borrowed(&self.intruder_history),
            wall_totals: self.wall_totals_raw(),
            neighbours: Cow::Borrowed(&self.neighbours),
            step_count: self.step_count,
            diagnostics: Cow::Borrowed(&self.diagnostics),
            energy_check: self.energy_check_state(),
            intruder_load: self.intruder_load,
            clumps: Cow::Borrowed(&self.clumps),
        }
    }

    pub(crate) fn from_kernel_state(state: KernelState<'_>) -> Simulation {
        let mut sim = Simulation::new(state.contact.into_owned(), state.numerics.into_owned());
        sim.particles = state.particles.into_owned();
        sim.walls = state.walls.into_owned();
        sim.wall_history = state.wall_history.into_owned();
        sim.intruder = state.intruder.into_owned();
        sim.intruder_motion = state.intruder_motion.into_owned();
        sim.intruder_history = state.intruder_history.into_owned();
        sim.set_wall_totals_raw(state.wall_totals);
        sim.neighbours = state.neighbours.into_owned();
        sim.step_count = state.step_count;
        sim.diagnostics = state.diagnostics.into_owned();
        sim.set_energy_check_state(state.energy_check);
        sim.intruder_load = state.intruder_load;
        sim.clumps = state.clumps.into_owned();
        sim.after_load();
        sim
    }

    /// The complete kernel state as bytes (format 4's payload of a `simulation` checkpoint);
    /// equal states give equal bytes, which the determinism tests compare.
    pub fn encode_state(&self) -> Vec<u8> {
        encode(&self.kernel_state())
    }

    /// Restores a state written by [`Simulation::encode_state`].
    pub fn decode_state(bytes: &[u8]) -> R<Simulation> {
        Ok(Simulation::from_kernel_state(decode(bytes)?))
    }

    /// Restores a kernel state from a checkpoint payload of format `format` (a bare kernel
    /// state, as `kphi bench` writes).
    pub fn load_payload(payload: &[u8], format: u32) -> R<Simulation> {
        if format >= FIRST_SERDE_FORMAT {
            Simulation::decode_state(payload)
        } else {
            legacy::load_simulation(&mut StateReader::new(payload, format))
        }
    }
}
