//! Pouring: grains inserted in seeded lattice batches above the bed (random orientations for
//! clumps, sampled diameters), a batch no taller than for spheres.

use super::super::rigid_body::Quaternion;
use super::super::scene::GRAVITY;
use super::super::shapes::GrainShape;
use super::super::vec3;
use super::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

impl SceneRun {
    /// Layers per batch: 3 for spheres; fewer for clumps, so that a batch is no taller (and its
    /// top layer falls no faster) than a batch of spheres.
    pub(super) fn layers_per_batch(&self) -> usize {
        let ratio = self.scene.grain_extent() / self.scene.grain_diameter;
        ((LAYERS_PER_BATCH as f64 / ratio + 1e-9).floor() as usize).clamp(1, LAYERS_PER_BATCH)
    }

    pub(super) fn batch_interval_steps(&self) -> u64 {
        let d = self.scene.grain_diameter;
        let extent = self.scene.grain_extent();
        let fall = self.layers_per_batch() as f64 * INSERT_SPACING * extent + 1.5 * d;
        ((2.0 * fall / GRAVITY).sqrt() / self.sim.numerics.dt).ceil() as u64
    }

    pub(super) fn highest_grain(&self) -> f64 {
        self.sim
            .particles
            .position
            .iter()
            .map(|p| p[2])
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Inserts up to one batch of grains on a jittered lattice above everything present.
    /// Returns false if the container is too full to take a batch now.
    pub(super) fn insert_batch(&mut self) -> bool {
        self.insert_lattice(Some(self.layers_per_batch()))
    }

    /// Places every grain still to pour at once, on the pour's lattice continued layer above
    /// layer (no gap between batches) up to the container's top: the preset's full grain count
    /// in one state, for the throughput and memory of a scene too large to prepare here
    /// (`kphi bench --job lattice`). Returns the grains placed; fewer than remained when the
    /// container is full first.
    pub fn fill_pour_lattice(&mut self) -> usize {
        let before = self.sim.grain_count();
        self.insert_lattice(None);
        self.sim.grain_count() - before
    }

    /// `layers` lattice layers (refused if their top is above the container's), or with `None`
    /// as many as the grains still to pour need and the container holds.
    fn insert_lattice(&mut self, layers: Option<usize>) -> bool {
        let scene = &self.scene;
        let d = scene.grain_diameter;
        // Lattice sites one grain extent (largest diameter, or a clump's length) apart.
        let extent = scene.grain_extent();
        let r = 0.5 * extent;
        // A clump reaches (extent − d)/2 further from its centre than a sphere.
        let reach = 0.5 * (extent - d);
        let spacing = INSERT_SPACING * extent;
        let inner = if self.sim.intruder.is_some() {
            scene.intruder_radius() + 0.6 * d + reach
        } else {
            0.0
        };
        let outer = 0.5 * scene.container_diameter - 0.6 * d - reach;
        let highest = self.highest_grain();
        let bottom = if highest.is_finite() {
            highest + 1.5 * d + reach
        } else {
            r + 0.5 * d
        };
        let remaining = self.grains_target.saturating_sub(self.sim.grain_count());
        let fill = layers.is_none();
        let layers = match layers {
            Some(layers) => {
                let top = bottom + (layers - 1) as f64 * spacing;
                if top + r > scene.container_height {
                    return false;
                }
                layers
            }
            None => {
                let fit = ((scene.container_height - r - bottom) / spacing).floor();
                if fit < 0.0 {
                    return false;
                }
                fit as usize + 1
            }
        };
        let across = (outer / spacing).floor() as i64;
        let mut sites = Vec::new();
        for layer in 0..layers {
            // A batch's sites are drawn from all its layers (the shuffle below); a fill stops
            // at the layer that holds the last grain.
            if fill && sites.len() >= remaining {
                break;
            }
            // Offset alternate layers by half a spacing.
            let shift = if layer % 2 == 1 { 0.5 * spacing } else { 0.0 };
            for iy in -across - 1..=across {
                for ix in -across - 1..=across {
                    let x = ix as f64 * spacing + shift;
                    let y = iy as f64 * spacing + shift;
                    let rho = (x * x + y * y).sqrt();
                    if rho >= inner && rho <= outer {
                        sites.push([x, y, bottom + layer as f64 * spacing]);
                    }
                }
            }
        }
        // Fisher–Yates with the scene's named RNG, then the first `remaining` sites.
        for k in (1..sites.len()).rev() {
            let j = self.rng.gen_range(0..=k);
            sites.swap(k, j);
        }
        sites.truncate(remaining);
        // Insert in lattice order (bottom first), jittered.
        sites.sort_by(|a, b| (a[2], a[1], a[0]).partial_cmp(&(b[2], b[1], b[0])).unwrap());
        for site in sites {
            let jitter = [
                self.rng.gen_range(-INSERT_JITTER..INSERT_JITTER) * d,
                self.rng.gen_range(-INSERT_JITTER..INSERT_JITTER) * d,
                self.rng.gen_range(-INSERT_JITTER..INSERT_JITTER) * d,
            ];
            let mut p = vec3::add(site, jitter);
            let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if rho > outer {
                p[0] *= outer / rho;
                p[1] *= outer / rho;
            }
            match (self.scene.grain_shape, &self.scene.size_distribution) {
                (GrainShape::Sphere, None) => {
                    self.sim.add_sphere(p, [0.0; 3], 0.5 * d);
                }
                (GrainShape::Sphere, Some(sizes)) => {
                    let diameter = sizes.sample(&mut self.rng);
                    self.sim.add_sphere(p, [0.0; 3], 0.5 * diameter);
                }
                (shape, _) => {
                    let q = random_orientation(&mut self.rng);
                    self.sim.add_clump(p, q, shape, 0.5 * d);
                }
            }
        }
        self.sim.invalidate_neighbours();
        true
    }
}

/// A uniformly random orientation (Shoemake 1992), from the scene's RNG.
pub(super) fn random_orientation(rng: &mut ChaCha8Rng) -> Quaternion {
    let u1: f64 = rng.gen();
    let u2: f64 = rng.gen();
    let u3: f64 = rng.gen();
    let tau = 2.0 * std::f64::consts::PI;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    Quaternion {
        w: b * (tau * u3).cos(),
        x: a * (tau * u2).sin(),
        y: a * (tau * u2).cos(),
        z: b * (tau * u3).sin(),
    }
}
