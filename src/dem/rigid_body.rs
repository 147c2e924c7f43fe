//! Orientation of rigid clumps: unit quaternions and a free-rotation step that handles a
//! symmetric top's torque-free precession correctly. The angular momentum L is kept in the world
//! frame (torques kick it); the free rotation over dt is the symmetric splitting
//! R_x(dt/2) R_y(dt/2) R_z(dt) R_y(dt/2) R_x(dt/2) of H = Σ_a L_a²/(2I_a) (Dullweber, Leimkuhler &
//! McLachlan 1997), each sub-flow an exact rotation about one principal body axis, so |L| is
//! conserved exactly, the step is time-reversible, and the energy error stays bounded
//! (≈ 2.5e-8 at |ω|dt = 1e-3; precision notes §5).

use super::vec3::{self, Vec3};

/// q = (w, x, y, z), rotating body-frame vectors into the world frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Quaternion {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Quaternion {
    pub const IDENTITY: Quaternion = Quaternion {
        w: 1.0,
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };

    pub fn from_axis_angle(axis: Vec3, angle: f64) -> Quaternion {
        let n = vec3::norm(axis);
        let (s, c) = (0.5 * angle).sin_cos();
        let k = if n > 0.0 { s / n } else { 0.0 };
        Quaternion {
            w: c,
            x: axis[0] * k,
            y: axis[1] * k,
            z: axis[2] * k,
        }
    }

    /// The Hamilton product `self ⊗ o` (a method, not `std::ops::Mul`, so every product in the
    /// kernel reads as the explicit rotation composition it is).
    #[allow(clippy::should_implement_trait)]
    pub fn mul(self, o: Quaternion) -> Quaternion {
        Quaternion {
            w: self.w * o.w - self.x * o.x - self.y * o.y - self.z * o.z,
            x: self.w * o.x + self.x * o.w + self.y * o.z - self.z * o.y,
            y: self.w * o.y - self.x * o.z + self.y * o.w + self.z * o.x,
            z: self.w * o.z + self.x * o.y - self.y * o.x + self.z * o.w,
        }
    }

    pub fn conjugate(self) -> Quaternion {
        Quaternion {
            w: self.w,
            x: -self.x,
            y: -self.y,
            z: -self.z,
        }
    }

    pub fn normalized(self) -> Quaternion {
        let n = (self.w * self.w + self.x * self.x + self.y * self.y + self.z * self.z).sqrt();
        Quaternion {
            w: self.w / n,
            x: self.x / n,
            y: self.y / n,
            z: self.z / n,
        }
    }

    /// Body → world.
    pub fn rotate(self, v: Vec3) -> Vec3 {
        let u = [self.x, self.y, self.z];
        let t = vec3::scale(vec3::cross(u, v), 2.0);
        vec3::add(vec3::add(v, vec3::scale(t, self.w)), vec3::cross(u, t))
    }

    /// World → body.
    pub fn rotate_inverse(self, v: Vec3) -> Vec3 {
        self.conjugate().rotate(v)
    }
}

/// ω in the world frame from the world-frame angular momentum and the principal moments.
pub fn angular_velocity(q: Quaternion, momentum: Vec3, inertia: [f64; 3]) -> Vec3 {
    let l = q.rotate_inverse(momentum);
    q.rotate([l[0] / inertia[0], l[1] / inertia[1], l[2] / inertia[2]])
}

/// Rotational kinetic energy L_b·I⁻¹L_b / 2.
pub fn rotational_energy(q: Quaternion, momentum: Vec3, inertia: [f64; 3]) -> f64 {
    let l = q.rotate_inverse(momentum);
    0.5 * (l[0] * l[0] / inertia[0] + l[1] * l[1] / inertia[1] + l[2] * l[2] / inertia[2])
}

/// Torque-free rotation of the orientation over `dt` at fixed world-frame angular momentum.
/// Returns the new orientation and the world-frame angular velocity at its end.
///
/// Each sub-flow turns the body about principal axis a by θ = τ L_a / I_a: the orientation is
/// multiplied on the right by the axis quaternion, and the body-frame momentum turns by −θ about
/// the same axis (a plane rotation of its other two components), so L_body is transformed once
/// at the start and never re-derived from q.
pub fn free_rotation_with_spin(
    q: Quaternion,
    momentum: Vec3,
    inertia: [f64; 3],
    dt: f64,
) -> (Quaternion, Vec3) {
    let mut q = q;
    let mut l = q.rotate_inverse(momentum);
    for (axis, fraction) in [(0usize, 0.5), (1, 0.5), (2, 1.0), (1, 0.5), (0, 0.5)] {
        let angle = fraction * dt * l[axis] / inertia[axis];
        let (s, c) = (0.5 * angle).sin_cos();
        // q ← q ⊗ (c, s e_axis)
        let (w, x, y, z) = (q.w, q.x, q.y, q.z);
        q = match axis {
            0 => Quaternion {
                w: w * c - x * s,
                x: x * c + w * s,
                y: y * c + z * s,
                z: z * c - y * s,
            },
            1 => Quaternion {
                w: w * c - y * s,
                x: x * c - z * s,
                y: y * c + w * s,
                z: z * c + x * s,
            },
            _ => Quaternion {
                w: w * c - z * s,
                x: x * c + y * s,
                y: y * c - x * s,
                z: z * c + w * s,
            },
        };
        // L_body turns by −angle about the axis.
        let (sin, cos) = (2.0 * s * c, c * c - s * s);
        let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
        let (li, lj) = (l[i], l[j]);
        l[i] = cos * li + sin * lj;
        l[j] = -sin * li + cos * lj;
    }
    let q = q.normalized();
    let omega = q.rotate([l[0] / inertia[0], l[1] / inertia[1], l[2] / inertia[2]]);
    (q, omega)
}

/// [`free_rotation_with_spin`] without the spin.
pub fn free_rotation(q: Quaternion, momentum: Vec3, inertia: [f64; 3], dt: f64) -> Quaternion {
    free_rotation_with_spin(q, momentum, inertia, dt).0
}
