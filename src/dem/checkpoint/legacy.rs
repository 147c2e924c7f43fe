//! Readers of checkpoint formats 1–3, written field by field as raw little-endian bits before
//! the codecs moved to serde + postcard (format 4). Nothing writes these formats any more; the
//! readers stay so that beds and checkpoints of the same kernel model still load. A format-1
//! file can only carry kernel model `kphi-dem-1` (format 2 came before `kphi-dem-2`), so the
//! model check refuses it before this reader runs; its branches are tested on converted files.
//!
//! Layout of a kernel state: contact parameters, numerics, the particle arrays, walls with their
//! tangential histories, intruder and its motion, the neighbour list, counters and diagnostics,
//! the intruder load and (format ≥ 2) the clump section.

use super::super::boundaries::{Intruder, Wall, WallMaterial, WallShape};
use super::super::neighbours::NeighbourList;
use super::super::params::{
    ContactParams, GrainMaterial, NumericsParams, RollingModel, SurfaceFriction,
};
use super::super::particles::Particles;
use super::super::simulation::{Diagnostics, IntruderMotion, Simulation};
use super::super::vec3::{self, Vec3};
use super::{CheckpointError, R};

pub(crate) struct StateReader<'a> {
    data: &'a [u8],
    position: usize,
    /// Format version of the file the data came from.
    pub(crate) format: u32,
}

impl<'a> StateReader<'a> {
    pub(crate) fn new(data: &'a [u8], format: u32) -> Self {
        StateReader {
            data,
            position: 0,
            format,
        }
    }
    /// Bytes read so far (where a malformed field starts).
    pub fn position(&self) -> usize {
        self.position
    }
    pub(crate) fn take(&mut self, n: usize) -> R<&'a [u8]> {
        if self.position + n > self.data.len() {
            return Err(CheckpointError::Malformed(self.position));
        }
        let s = &self.data[self.position..self.position + n];
        self.position += n;
        Ok(s)
    }
    pub fn u8(&mut self) -> R<u8> {
        Ok(self.take(1)?[0])
    }
    pub fn u32(&mut self) -> R<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    pub fn u64(&mut self) -> R<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    pub fn f64(&mut self) -> R<f64> {
        Ok(f64::from_bits(self.u64()?))
    }
    pub fn bool(&mut self) -> R<bool> {
        Ok(self.u8()? != 0)
    }
    pub(crate) fn len(&mut self) -> R<usize> {
        let n = self.u64()? as usize;
        if n > self.data.len() {
            return Err(CheckpointError::Malformed(self.position));
        }
        Ok(n)
    }
    pub fn str(&mut self) -> R<String> {
        let n = self.len()?;
        String::from_utf8(self.take(n)?.to_vec())
            .map_err(|_| CheckpointError::Malformed(self.position))
    }
    pub fn vec3(&mut self) -> R<Vec3> {
        Ok([self.f64()?, self.f64()?, self.f64()?])
    }
    pub fn f64s(&mut self) -> R<Vec<f64>> {
        let n = self.len()?;
        (0..n).map(|_| self.f64()).collect()
    }
    pub fn vec3s(&mut self) -> R<Vec<Vec3>> {
        let n = self.len()?;
        (0..n).map(|_| self.vec3()).collect()
    }
    pub fn u32s(&mut self) -> R<Vec<u32>> {
        let n = self.len()?;
        (0..n).map(|_| self.u32()).collect()
    }
    pub fn u8s(&mut self) -> R<Vec<u8>> {
        let n = self.len()?;
        Ok(self.take(n)?.to_vec())
    }
    /// True when everything has been read (optional trailing sections are absent).
    pub fn at_end(&self) -> bool {
        self.position == self.data.len()
    }
}

fn read_friction(r: &mut StateReader) -> R<SurfaceFriction> {
    Ok(SurfaceFriction {
        sliding: r.f64()?,
        rolling: r.f64()?,
    })
}

/// Restores a kernel state of formats 1–3.
pub(crate) fn load_simulation(r: &mut StateReader) -> R<Simulation> {
    let material = GrainMaterial {
        density: r.f64()?,
        shear_modulus: r.f64()?,
        poisson_ratio: r.f64()?,
        restitution: r.f64()?,
    };
    let grain_grain = read_friction(r)?;
    let grain_intruder = read_friction(r)?;
    let grain_wall = read_friction(r)?;
    let rolling_model = match r.u8()? {
        0 => RollingModel::OwnSpin,
        1 => RollingModel::RelativeCdt,
        _ => return Err(CheckpointError::Malformed(r.position)),
    };
    let numerics = NumericsParams {
        dt: r.f64()?,
        skin: r.f64()?,
        gravity: r.vec3()?,
        max_overlap_fraction: r.f64()?,
        max_speed: r.f64()?,
        spatial_sort_min_grains: r.u64()? as usize,
    };
    let mut sim = Simulation::new(
        ContactParams {
            material,
            grain_grain,
            grain_intruder,
            grain_wall,
            rolling_model,
        },
        numerics,
    );
    sim.particles = Particles {
        id: r.u32s()?,
        position: r.vec3s()?,
        velocity: r.vec3s()?,
        angular_velocity: r.vec3s()?,
        force: r.vec3s()?,
        torque: r.vec3s()?,
        radius: r.f64s()?,
        mass: r.f64s()?,
        inertia: r.f64s()?,
        reference_position: r.vec3s()?,
    };
    let n_walls = r.u64()? as usize;
    for _ in 0..n_walls {
        let shape = match r.u8()? {
            0 => WallShape::Plane {
                point: r.vec3()?,
                normal: r.vec3()?,
            },
            1 => WallShape::CylinderInner {
                axis_xy: [r.f64()?, r.f64()?],
                radius: r.f64()?,
            },
            _ => return Err(CheckpointError::Malformed(r.position)),
        };
        let material = match r.u8()? {
            0 => WallMaterial::Container,
            1 => WallMaterial::IntruderLike,
            2 => WallMaterial::Frictionless,
            _ => return Err(CheckpointError::Malformed(r.position)),
        };
        // Checkpointed scenes have fixed walls (an element test is not checkpointed).
        sim.walls.push(Wall {
            shape,
            material,
            velocity: vec3::ZERO,
        });
        sim.wall_history.push(r.vec3s()?);
    }
    if r.bool()? {
        sim.intruder = Some(Intruder {
            bottom_centre: r.vec3()?,
            radius: r.f64()?,
            length: r.f64()?,
            velocity: r.vec3()?,
        });
    }
    if r.bool()? {
        sim.intruder_motion = Some(IntruderMotion {
            start: r.vec3()?,
            start_step: r.u64()?,
        });
    }
    sim.intruder_history = r.vec3s()?;
    let mut totals = [[0.0; 3]; super::super::simulation::MAX_WALLS];
    for v in totals.iter_mut() {
        *v = r.vec3()?;
    }
    sim.set_wall_totals_raw(totals);
    sim.neighbours = NeighbourList {
        pair_first: r.u32s()?,
        pair_second: r.u32s()?,
        history: r.vec3s()?,
        row_start: r.u32s()?,
        transposed_start: r.u32s()?,
        transposed_pairs: r.u32s()?,
        builds: r.u64()?,
    };
    sim.step_count = r.u64()?;
    sim.diagnostics = Diagnostics {
        max_overlap_fraction: r.f64()?,
        max_stiffness_number: r.f64()?,
        contacts_last_step: r.u64()?,
        sliding_last_step: r.u64()?,
        spatial_sorts: r.u64()?,
    };
    let energy = r.f64()?;
    sim.set_energy_check_state(energy);
    let mut v = [[0.0; 3]; 6];
    for x in v.iter_mut() {
        *x = r.vec3()?;
    }
    sim.intruder_load = super::super::boundaries::IntruderLoad {
        total_force: v[0],
        total_torque: v[1],
        bottom_force: v[2],
        side_force: v[3],
        rim_force: v[4],
        top_force: v[5],
        contacts: r.u32()?,
        contacts_per_part: [r.u32()?, r.u32()?, r.u32()?, r.u32()?],
    };
    if r.format >= 2 && r.bool()? {
        let mut c = super::super::clumps::Clumps {
            body_of: r.u32s()?,
            offset: r.vec3s()?,
            arm: r.vec3s()?,
            rolling_capacity: r.f64s()?,
            first_member: r.u32s()?,
            member_count: r.u32s()?,
            position: r.vec3s()?,
            velocity: r.vec3s()?,
            ..Default::default()
        };
        let n = r.len()?;
        for _ in 0..n {
            c.orientation.push(super::super::rigid_body::Quaternion {
                w: r.f64()?,
                x: r.f64()?,
                y: r.f64()?,
                z: r.f64()?,
            });
        }
        c.momentum = r.vec3s()?;
        c.mass = r.f64s()?;
        let n = r.len()?;
        for _ in 0..n {
            c.inertia.push(r.vec3()?);
        }
        c.force = r.vec3s()?;
        c.torque = r.vec3s()?;
        sim.clumps = Some(c);
    }
    sim.after_load();
    Ok(sim)
}
